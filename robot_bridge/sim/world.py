"""`SimWorld`: the Fetch, the participant and the experimenter stepped together.

The world is what a `RobotBackend` wraps: start a primitive, hold, resume,
reverse, e-stop, step time, read the robot's FACT columns and the latest
keypoints. It is deterministic given the profile, the seed and the sequence of
calls; pose noise is indexed by camera frame, so two callers stepping at
different rates see the same noise, while the smoothed movements differ only
by the integration step.
"""

from __future__ import annotations

import numpy as np

from policy.fact_schema import HandoverType, Otp
from policy.vocabulary import NEEDS_OTP, Primitive
from robot_bridge.backend import BackendState
from robot_bridge.lab import LabLayout
from robot_bridge.sim.experimenter import Experimenter
from robot_bridge.sim.fetch import KinematicFetch, Phase, otp_pose
from robot_bridge.sim.outcomes import EpisodeOutcome
from robot_bridge.sim.participant import Participant, ParticipantProfile

# Which primitive may start in which phase, and what to say otherwise.
_ALLOWED = {
    Primitive.APPROACH: (Phase.AT_STORAGE,),
    Primitive.REACH: (Phase.AT_PARTICIPANT,),
    Primitive.RETRACT: (Phase.AT_PARTICIPANT, Phase.EXTENDED),
    Primitive.STORAGE_EXCHANGE: (Phase.AT_STORAGE_DESK,),
}
_WHERE = {
    Primitive.APPROACH: "at the storage desk facing the participant",
    Primitive.REACH: "at the participant with the arm tucked",
    Primitive.RETRACT: "at the participant",
    Primitive.STORAGE_EXCHANGE: "at the storage desk after a retract",
}


class SimRefusal(Exception):
    """The simulated robot cannot do that now; `reason` says why (shown to the operator)."""

    def __init__(self, reason: str):
        super().__init__(reason)
        self.reason = reason


def sample_lab(rng: np.random.Generator) -> LabLayout:
    storage_x = float(rng.uniform(-0.55, -0.25))
    return LabLayout(
        storage_x=storage_x,
        participant_x=storage_x - float(rng.uniform(1.35, 1.6)),
        y=float(rng.uniform(2.5, 4.0)),
        speed_factor=float(rng.uniform(0.97, 1.03)),
    )


class SimWorld:
    """One simulated session.

    `auto_storage_exchange`: the experimenter's AP4 starts by itself when a retract
    ends (as in the published system); with False the robot waits at the storage
    desk for an explicit STORAGE_EXCHANGE.
    """

    def __init__(self, profile: ParticipantProfile, seed: int, auto_storage_exchange: bool = True):
        self.profile = profile
        self.seed = seed
        rng = np.random.default_rng([seed, 1])
        self.fetch = KinematicFetch(lab=sample_lab(rng))
        self.participant = Participant(profile, seed)
        self.experimenter = Experimenter(np.random.default_rng([seed, 2]))
        self.auto_storage_exchange = auto_storage_exchange
        self.t = 0.0
        self.episode = 0
        self._approaches = 0
        self.otp: Otp = Otp.MIDDLE
        self.estopped = False
        self._last_type: HandoverType | None = None

    # ------------------------------------------------------------ commands

    def start_primitive(self, primitive: Primitive, otp: Otp | None = None) -> None:
        """Start `primitive` now; raises SimRefusal when it does not fit the robot's phase."""
        if self.estopped:
            raise SimRefusal("e-stop is latched: reset it first")
        fetch = self.fetch
        if fetch.running is not None:
            what = "held" if fetch.running.held else "running"
            raise SimRefusal(
                f"{fetch.running.primitive.value} is still {what}: hold, reverse or let it finish first"
            )
        if fetch.phase not in _ALLOWED[primitive]:
            raise SimRefusal(
                f"{primitive.value} needs the robot {_WHERE[primitive]}; it is {fetch.phase.value}"
            )
        if otp is not None and primitive in NEEDS_OTP:
            self.otp = otp
        exchange = None
        if primitive is Primitive.STORAGE_EXCHANGE:
            exchange = self.experimenter.exchange_seconds(self._last_type, self.participant.plan.type)
        segments = fetch.build(primitive, self.otp, exchange)
        if primitive is Primitive.APPROACH:
            self.episode = self._approaches
            self._approaches += 1
            self.participant.plan.episode = self.episode
        if primitive is Primitive.RETRACT:
            self._last_type = self.participant.plan.type
        fetch.start(primitive, segments)
        expected = sum(seg.duration for seg in segments)
        used = self.otp if primitive in (Primitive.APPROACH, Primitive.REACH) else None
        self.participant.on_action(primitive, self.t, used, expected)

    def hold(self) -> None:
        """Freeze the running primitive (no-op when nothing runs)."""
        if self.fetch.running is not None:
            self.fetch.running.held = True
            self.fetch.speeds = (0.0, 0.0, 0.0)

    def resume(self) -> None:
        if self.estopped:
            raise SimRefusal("e-stop is latched: reset it first")
        if self.fetch.running is None:
            raise SimRefusal("nothing to resume: no primitive is running")
        self.fetch.running.held = False

    def reverse(self) -> None:
        """Run the current primitive backwards toward its start (also un-holds it)."""
        if self.estopped:
            raise SimRefusal("e-stop is latched: reset it first")
        run = self.fetch.running
        if run is None:
            raise SimRefusal("nothing to reverse: no primitive is running")
        run.direction = -run.direction
        run.held = False

    def stop(self) -> None:
        """E-stop: everything halts where it is and stays held until `reset`."""
        self.estopped = True
        self.hold()

    def reset(self) -> None:
        """Clear the e-stop; nothing resumes by itself."""
        self.estopped = False

    # ------------------------------------------------------------ time

    def step(self, dt: float) -> None:
        if dt <= 0:
            return
        for event in self.fetch.step(dt):
            self.participant.on_robot_event(event.kind, event.primitive, self.t + dt)
            if (
                event.kind == "done"
                and event.primitive is Primitive.RETRACT
                and self.auto_storage_exchange
                and not self.estopped
            ):
                exchange = self.experimenter.exchange_seconds(self._last_type, self.participant.plan.type)
                self.fetch.start(
                    Primitive.STORAGE_EXCHANGE,
                    self.fetch.build(Primitive.STORAGE_EXCHANGE, self.otp, exchange),
                )
        self.t = round(self.t + dt, 9)  # keeps 0.1 s steps on clean decimals
        self.participant.step(self.t, dt, self.fetch)

    # ------------------------------------------------------------ state

    def robot(self) -> BackendState:
        """The robot as every backend reports it (`robot_bridge.backend.BackendState`)."""
        fetch = self.fetch
        status, base_status, arm_status = fetch.statuses()
        linear, angular, arm = fetch.control_inputs()
        run = fetch.running
        x, y, theta = fetch.base
        return BackendState(
            t=float(self.t),
            episode=self.episode,
            status=status,
            arm_status=arm_status,
            base_status=base_status,
            otp=self.otp,
            base_linear=linear,
            base_angular=angular,
            arm_linear=arm,
            base_x=x,
            base_y=y,
            base_theta=theta,
            gripper=tuple(fetch.gripper),
            handover_goal=otp_pose(self.otp),
            primitive=run.primitive if run else None,
            progress=float(run.progress) if run else 0.0,
            held=bool(run.held) if run else False,
        )

    def pose(self) -> np.ndarray:
        """Latest keypoints (25, 4) float64: x, y, z normalised to [-1, 1], confidence in [0, 1]."""
        return self.participant.pose(self.t)

    @property
    def phase(self) -> Phase:
        return self.fetch.phase

    @property
    def outcomes(self) -> list[EpisodeOutcome]:
        return self.participant.outcomes

    def truth(self) -> dict:
        """Hidden truth: profile, per-episode needs/cues/actions, outcomes, distractors, OTP preference."""
        out = self.participant.truth()
        out["seed"] = self.seed
        out["lab"] = {
            "storage_x": self.fetch.lab.storage_x,
            "participant_x": self.fetch.lab.participant_x,
            "y": self.fetch.lab.y,
            "speed_factor": self.fetch.lab.speed_factor,
        }
        minutes = int(self.t // 60) + 1
        out["preference_by_minute"] = [
            round(self.participant.lateral_preference(60.0 * m), 4) for m in range(minutes)
        ]
        return out
