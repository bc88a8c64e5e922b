"""The simulated participant: hidden needs over an hour-long birdhouse task, visible cues, reactions.

The participant crafts, and every 1-3 minutes needs a handover (robot-to-human,
human-to-robot or both). Their cues precede their needs: crafting winds down,
then they look toward the robot at the storage desk (sometimes raising a hand);
when the robot is in front of them they extend a hand on their preferred side;
when the object has changed hands they withdraw. Distractor gestures (looking
around, scratching, drinking, stretching, reaching aside) happen while they
craft. The robot's actions are scored against the hidden `ready` times
(outcomes.py), so a policy can be evaluated in closed loop.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

import numpy as np

from policy.fact_schema import HandoverType, Otp
from policy.vocabulary import Primitive
from robot_bridge.sim.body import NUM_CHANNELS, BodyRenderer, Ch
from robot_bridge.sim.fetch import KinematicFetch
from robot_bridge.sim.noise import NoiseStream
from robot_bridge.sim.outcomes import EpisodeOutcome, EpisodePlan, outcome_of
from robot_bridge.sim.profile import ParticipantProfile, otp_for_lateral

__all__ = ["Participant", "ParticipantProfile", "Distractor", "Engagement"]

_TYPES = (HandoverType.ROBOT_TO_HUMAN, HandoverType.HUMAN_TO_ROBOT, HandoverType.BOTH)
_TYPE_P = (0.45, 0.35, 0.20)
# Per hand: extend, lateral, withdraw, raise channels.
_HAND_CHANNELS = {
    h: (Ch[f"EXT_{h}"], Ch[f"EXTLAT_{h}"], Ch[f"WITHDRAW_{h}"], Ch[f"RAISE_{h}"], Ch[f"GRASP_{h}"])
    for h in ("R", "L")
}
# How long the exchange at the gripper takes (gripper at the OTP -> the hand withdraws), calibrated to
# the published study's autonomous condition (robot paused 21.1 s at the work desk on average, docs/
# SIMULATION.md): a log-normal per episode around a median per handover type, times the participant's
# own pace (`grasp_scale`), clipped to EXCHANGE_RANGE_S.
EXCHANGE_MEDIAN_S = {
    HandoverType.ROBOT_TO_HUMAN: 16.5,
    HandoverType.HUMAN_TO_ROBOT: 14.0,
    HandoverType.BOTH: 23.0,
}
EXCHANGE_SPREAD = 0.4  # sigma of the per-episode log-normal
EXCHANGE_RANGE_S = (1.5, 45.0)
_DISTRACTORS = ("look_around", "scratch", "drink", "stretch", "aside")
_DISTRACTOR_P = (0.30, 0.20, 0.15, 0.15, 0.20)


class Engagement(str, Enum):
    """What the participant is doing with respect to the robot."""

    CRAFTING = "CRAFTING"  # working; their next need is coming (cues start before it)
    AWAITING = "AWAITING"  # the robot is on its way
    AT_ROBOT = "AT_ROBOT"  # the robot is in front of them, arm tucked
    TRANSFER = "TRANSFER"  # the arm is reaching or at the OTP


@dataclass(frozen=True)
class Distractor:
    start: float
    duration: float
    kind: str
    hand: str
    amplitude: float
    toward_storage: bool  # look_around only: looks like the call for the robot

    def as_dict(self) -> dict:
        return {
            "start": round(self.start, 3),
            "duration": round(self.duration, 3),
            "kind": self.kind,
            "hand": self.hand,
            "amplitude": round(self.amplitude, 3),
            "toward_storage": self.toward_storage,
        }


def exchange_time(kind: HandoverType, pace: float, rng: np.random.Generator) -> float:
    """Seconds from the gripper reaching the OTP to the participant withdrawing (one draw of `rng`)."""
    hold = EXCHANGE_MEDIAN_S[HandoverType(kind)] * pace * float(rng.lognormal(0.0, EXCHANGE_SPREAD))
    return float(np.clip(hold, *EXCHANGE_RANGE_S))


class Participant:
    def __init__(self, profile: ParticipantProfile, seed: int):
        self.profile = profile
        self._rng = np.random.default_rng([seed, 7])
        self._wander = NoiseStream(seed, 11, 1, smooth_frames=2.0)
        self.body = BodyRenderer(
            seed,
            profile.body_scale,
            profile.body_offset,
            profile.jitter,
            profile.craft_amplitude,
            profile.dropout_rate,
            profile.pose_rate_hz,
            depth=profile.depth,
            roll_deg=profile.roll_deg,
            aspect=profile.aspect,
            shoulder_scale=profile.shoulder_scale,
            arm_scale=profile.arm_scale,
        )
        self.channels = np.zeros(NUM_CHANNELS)
        self.channels[Ch.CRAFT] = 1.0
        self.channels[Ch.PITCH] = -0.6
        self.engagement = Engagement.CRAFTING
        self.plans: list[EpisodePlan] = []
        self.outcomes: list[EpisodeOutcome] = []
        self.distractors: list[Distractor] = []
        self._settle_until = 0.0  # hand stays withdrawn until then after a transfer
        self._grasp_done: float | None = None
        self.plan = self._new_plan(episode=0, ready=self._work_time(first=True))
        self._next_distractor = self._rng.exponential(60.0 / profile.distractor_rate_per_min)

    # ------------------------------------------------------------ the hidden script

    def _work_time(self, first: bool = False) -> float:
        mean = self.profile.work_mean_s * (0.5 if first else 1.0)
        return float(np.clip(mean * self._rng.lognormal(0.0, 0.35), 25.0, 260.0))

    def lateral_preference(self, t: float) -> float:
        """Their lateral OTP preference at time t: the profile's drift plus a slow wander."""
        return self.profile.preference_trend(t) + 0.1 * float(self._wander.at(int(t // 30))[0])

    def _new_plan(self, episode: int, ready: float, kind: HandoverType | None = None) -> EpisodePlan:
        p, rng = self.profile, self._rng
        lateral = self.lateral_preference(ready) + float(rng.normal(0.0, 0.1))
        hand = "R" if lateral > 0.25 else "L" if lateral < -0.25 else p.dominant_hand
        plan = EpisodePlan(
            episode=episode,
            type=kind or _TYPES[int(rng.choice(3, p=_TYPE_P))],
            lateral=lateral,
            preferred=otp_for_lateral(lateral),
            hand=hand,
            strength=float(np.clip(p.cue_strength * rng.uniform(0.75, 1.2), 0.25, 1.0)),
            start_form="raise" if rng.random() < p.raise_prob else "look",
        )
        lead = max(0.3, p.cue_lead_s + float(rng.normal(0.0, 0.3)))
        plan.start.ready = ready
        plan.start.cue_onset = ready - lead
        plan.start.prep_onset = plan.start.cue_onset - max(1.0, p.prep_s - lead + float(rng.normal(0.0, 0.5)))
        self.plans.append(plan)
        return plan

    # ------------------------------------------------------------ reactions to the robot

    def on_action(self, primitive: Primitive, t: float, otp: Otp | None, expected_s: float) -> None:
        """The robot started `primitive` at `t`; `expected_s` is its nominal duration."""
        plan, p, rng = self.plan, self.profile, self._rng
        if primitive is Primitive.APPROACH and self.engagement is Engagement.CRAFTING:
            arrival = t + expected_s
            plan.start.score("start_episode", t, arrival_t=arrival)  # they meet the robot when it arrives
            plan.otp_at_approach = otp
            onset = max(t + 2.5, arrival + p.transfer_delay_s + float(rng.normal(0.0, 0.6)))
            if plan.start.interrupted:  # they were not ready: finishing their step takes a moment
                onset = max(onset, arrival + float(rng.uniform(2.0, 6.0)))
            plan.transfer.cue_onset = onset
            plan.transfer.ready = onset + max(0.3, p.cue_lead_s * 0.7 + float(rng.normal(0.0, 0.25)))
            self.engagement = Engagement.AWAITING
        elif primitive is Primitive.REACH and self.engagement in (Engagement.AWAITING, Engagement.AT_ROBOT):
            plan.transfer.score("start_transfer", t, arrival_t=t + expected_s)  # the gripper at the OTP
            plan.otp_used = otp
            self.engagement = Engagement.TRANSFER
        elif primitive is Primitive.RETRACT and self.engagement in (Engagement.AT_ROBOT, Engagement.TRANSFER):
            if self.engagement is Engagement.TRANSFER:
                plan.complete.score("transfer_complete", t)
            else:
                plan.aborted = True
            self._finish_episode(t, retry=plan.aborted)

    def on_robot_event(self, kind: str, primitive: Primitive, t: float) -> None:
        """The robot arrived somewhere or gave up a primitive (FetchEvent kinds)."""
        plan, rng = self.plan, self._rng
        if kind == "done" and primitive is Primitive.APPROACH and self.engagement is Engagement.AWAITING:
            self.engagement = Engagement.AT_ROBOT
        elif kind == "done" and primitive is Primitive.REACH and self.engagement is Engagement.TRANSFER:
            plan.reached_at = t
            hold = exchange_time(plan.type, self.profile.grasp_scale, rng)
            if plan.otp_used is not None and plan.otp_used != plan.preferred:
                hold += float(rng.uniform(1.0, 2.0))  # reaching across to the other side
            plan.complete.cue_onset = t + hold
            plan.complete.ready = t + hold + float(rng.uniform(0.4, 1.1))
        elif kind == "cancelled" and primitive is Primitive.REACH and self.engagement is Engagement.TRANSFER:
            self.engagement = Engagement.AT_ROBOT
        elif (
            kind == "cancelled"
            and primitive is Primitive.APPROACH
            and self.engagement is not Engagement.CRAFTING
        ):
            plan.aborted = True
            self._finish_episode(t, retry=True)

    def _finish_episode(self, t: float, retry: bool) -> None:
        """Score the episode and plan the next need (soon, with the same type, if the need was not met)."""
        done = self.plan
        self.outcomes.append(outcome_of(done))
        self.engagement = Engagement.CRAFTING
        self._settle_until = t + 1.5
        if retry:
            self.plan = self._new_plan(done.episode + 1, t + float(self._rng.uniform(6.0, 15.0)), done.type)
        else:
            self.plan = self._new_plan(done.episode + 1, t + self._work_time())

    # ------------------------------------------------------------ behaviour over time

    def step(self, t: float, dt: float, fetch: KinematicFetch) -> None:
        target = self._targets(t, fetch)
        k = 1.0 - np.exp(-dt / self.profile.smoothing_s)
        self.channels += (target - self.channels) * k

    def camera_frame(self, t: float) -> int:
        """The pose camera's frame number at time t (its rate is the profile's 10-30 Hz)."""
        return int(t * self.profile.pose_rate_hz + 1e-6)

    def pose(self, t: float) -> np.ndarray:
        return self.body.render(self.channels, self.camera_frame(t))

    def _targets(self, t: float, fetch: KinematicFetch) -> np.ndarray:
        plan, s = self.plan, self.plan.strength
        g = np.zeros(NUM_CHANNELS)
        ext, lat, wd, raise_, grasp = _HAND_CHANNELS[plan.hand]
        carrying = plan.type is not HandoverType.ROBOT_TO_HUMAN
        lean = -0.45 * s * plan.lateral  # they lean toward the side they will hand over on
        if self.engagement is Engagement.CRAFTING:
            start = plan.start
            if t < self._settle_until:
                g[wd], g[Ch.PITCH] = 0.8, -0.3
            elif t < start.prep_onset:
                g[Ch.CRAFT], g[Ch.PITCH] = 1.0, -0.6
                self._distract(t, g)
            elif t < start.cue_onset:
                # Finishing the step: tools down, sitting back, leaning toward their side.
                g[Ch.CRAFT], g[Ch.PITCH], g[Ch.SIT_UP], g[Ch.LEAN_X] = 0.1, -0.25, 0.5 + 0.4 * s, 0.7 * lean
                g[ext] = 0.12 if carrying else 0.0
            else:
                g[Ch.CRAFT], g[Ch.PITCH], g[Ch.YAW] = 0.1, 0.15 + 0.3 * s, 0.4 + 0.45 * s
                g[Ch.SIT_UP], g[Ch.LEAN_X] = 0.4 + 0.4 * s, lean
                g[ext] = 0.12 if carrying else 0.0
                if plan.start_form == "raise" and self._raising(t - start.cue_onset, t - start.ready):
                    g[raise_] = 0.6 + 0.4 * s
                self._idiosyncratic(g)
            g[lat] = g[ext] * plan.lateral
            return g
        g[Ch.SIT_UP], g[Ch.LEAN_X] = 0.7 * s, lean
        offering = t >= (plan.transfer.cue_onset or 1e18)
        if self.engagement is Engagement.AWAITING and not offering:
            # The robot is coming: both hands get the object (or the space for it) ready in front of
            # them, eyes on it; as the robot gets close they look up at it.
            near = fetch.approach_fraction
            g[Ch.EXT_R] = g[Ch.EXT_L] = 0.3
            g[Ch.YAW], g[Ch.PITCH], g[Ch.SIT_UP] = (
                0.3 * s * (1.0 - near),
                (-0.4 if near < 0.6 else 0.1),
                0.3 * s,
            )
        elif offering:
            g[ext], g[Ch.PITCH] = 0.45 + 0.25 * s, 0.15  # offering: half way out, on their side
        if self.engagement is Engagement.TRANSFER:
            reach = fetch.arm_extension
            offer = 0.45 + 0.25 * s
            withdrawing = plan.complete.cue_onset is not None and t >= plan.complete.cue_onset
            holding = plan.reached_at is not None and not withdrawing
            g[ext] = 0.0 if withdrawing else offer + (1.0 - offer) * reach  # the hand meets the gripper
            g[wd] = 1.0 if withdrawing else 0.0
            g[grasp] = 1.0 if holding else (0.5 if withdrawing and not carrying else 0.0)  # keeps what it got
            g[Ch.PITCH] = -0.2 if withdrawing else -0.1  # eyes on the gripper and the object
            gripper_side = fetch.gripper[1] / 0.35  # robot's left (+y) is the participant's right (+lateral)
            g[lat] = g[ext] * (plan.lateral + (gripper_side - plan.lateral) * reach)
            return g
        g[lat] = g[ext] * plan.lateral
        return g

    def _idiosyncratic(self, g: np.ndarray) -> None:
        """This participant's own addition to the start cue (populations other than `default`)."""
        cue, a = self.profile.idiosyncratic_cue, self.profile.idiosyncratic_amplitude
        if cue is None:
            return
        if cue == "nod":
            g[Ch.PITCH] -= a
        elif cue == "sit_up":
            g[Ch.SIT_UP] += a
        elif cue == "lean":
            g[Ch.LEAN_X] += a * (1.0 if self.profile.dominant_hand == "L" else -1.0)
        elif cue == "scratch":
            g[Ch[f"SCRATCH_{self.profile.dominant_hand}"]] = a
        else:  # "drink"
            g[Ch[f"DRINK_{self.profile.dominant_hand}"]] = a

    @staticmethod
    def _raising(since_cue: float, since_ready: float) -> bool:
        """A raised hand for a couple of seconds, raised again every ~7 s while the robot does not come."""
        if since_cue < 2.5:
            return True
        return since_ready > 3.0 and (since_ready - 3.0) % 7.0 < 2.0

    def _distract(self, t: float, g: np.ndarray) -> None:
        active = self.distractors[-1] if self.distractors else None
        if active is not None and t < active.start + active.duration:
            self._apply_distractor(active, g)
            return
        if t < self._next_distractor:
            return
        rng = self._rng
        self._next_distractor = t + rng.exponential(60.0 / self.profile.distractor_rate_per_min)
        if t > self.plan.start.prep_onset - 4.0:
            return  # not right before a need: the cue would hide it
        hand = (
            self.profile.dominant_hand
            if rng.random() < 0.7
            else ("L" if self.profile.dominant_hand == "R" else "R")
        )
        event = Distractor(
            t,
            float(rng.uniform(1.5, 4.0)),
            str(rng.choice(_DISTRACTORS, p=_DISTRACTOR_P)),
            hand,
            float(rng.uniform(0.6, 1.0)),
            bool(rng.random() < 0.5),
        )
        self.distractors.append(event)
        self._apply_distractor(event, g)

    @staticmethod
    def _apply_distractor(d: Distractor, g: np.ndarray) -> None:
        a = d.amplitude
        g[Ch.CRAFT] = 0.3
        if d.kind == "look_around":  # a glance while the hands keep working
            g[Ch.CRAFT], g[Ch.PITCH], g[Ch.YAW] = 0.8, 0.3 * a, (0.7 if d.toward_storage else -0.7) * a
        elif d.kind == "scratch":
            g[Ch[f"SCRATCH_{d.hand}"]], g[Ch.PITCH] = a, 0.0
        elif d.kind == "drink":
            g[Ch[f"DRINK_{d.hand}"]], g[Ch.PITCH] = a, 0.2
        elif d.kind == "stretch":
            g[Ch.RAISE_R], g[Ch.RAISE_L], g[Ch.SIT_UP], g[Ch.PITCH] = 0.85 * a, 0.85 * a, a, 0.3
        else:
            g[Ch[f"ASIDE_{d.hand}"]] = a

    # ------------------------------------------------------------ what an observer sees

    def visible_cue(self, t: float) -> tuple[str, float] | None:
        """The cue a human watcher would notice now: (decision point, onset time), or None."""
        plan = self.plan
        if self.engagement is Engagement.CRAFTING and t >= plan.start.cue_onset and t >= self._settle_until:
            return "start_episode", float(plan.start.cue_onset)
        if self.engagement in (Engagement.AWAITING, Engagement.AT_ROBOT) and t >= (
            plan.transfer.cue_onset or 1e18
        ):
            return "start_transfer", float(plan.transfer.cue_onset)
        onset = plan.complete.cue_onset
        if self.engagement is Engagement.TRANSFER and onset is not None and t >= onset:
            return "transfer_complete", float(onset)
        return None

    def active_distractor(self, t: float) -> Distractor | None:
        d = self.distractors[-1] if self.distractors else None
        return d if d is not None and d.start <= t < d.start + d.duration else None

    def truth(self) -> dict:
        """The hidden truth for scoring and for the synthesis sidecar."""
        return {
            "profile": self.profile.as_dict(),
            "episodes": [plan.truth_dict() for plan in self.plans],
            "outcomes": [o.as_dict() for o in self.outcomes],
            "distractors": [d.as_dict() for d in self.distractors],
        }
