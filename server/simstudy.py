"""Simulated studies through the console itself: the real `LiveSession` on a simulated clock.

One implementation of the modes: the proposals, grace period, expiry, cooldown,
rejection hysteresis, confidence floor, stale-prediction rule and arming are
`server.live.LiveSession`'s, not a copy. Around it, per 0.1 s step:

- the robot is the real `robot_bridge.runtime.RobotRuntime` over the simulated
  world (`robot_bridge.sim.backend.SimBackend`), fed through a `CommandLink` whose
  `publish` hands each command to the runtime; acks and progress events come back
  to the session after the command's send returns, as they would over Zenoh;
- time is one simulated clock given to the session, the runtime and the commands;
- nothing is recorded (an in-memory recorder that keeps nothing: the FACT rows the
  scores need are kept by `robot_bridge.sim.study`'s recorder);
- a simulated operator holds the lease. Auto mode: it arms autonomy when the
  participant first shows a cue (ready), re-arms if the console disarmed, and
  commands the primitive by hand after `patience_s` at the participant with
  nothing happening (counted as timeouts). Assist mode: the scripted operator of
  `robot_bridge.sim.study` answers each proposal after a reaction time (approve,
  change the OTP, reject) and commands a primitive by hand when a cue goes
  unanswered.

Scores are the same as the simulator's own loop (`robot_bridge.sim.study._result`).
"""

from __future__ import annotations

import asyncio
import itertools
import time
import uuid

import numpy as np

from policy.bundle import PolicyBundle
from policy.runtime import PolicyRunner
from robot_bridge.primitives import PRIMITIVE_FOR_DECISION, DecisionPoint
from robot_bridge.protocol import CommandAck, new_command
from robot_bridge.runtime import RobotRuntime
from robot_bridge.sim.backend import SimBackend
from robot_bridge.sim.participant import ParticipantProfile
from robot_bridge.sim.study import STEP_S, SessionResult, StudyConfig, _AssistOperator, _Recorder, _result
from robot_bridge.sim.study import study_seed as study_seed
from robot_bridge.sim.world import SimWorld
from server.api_models import ProposalMsg, ProposalStatus
from server.control import ActionError
from server.live import LiveSession
from server.live_episodes import decision_point
from server.settings import Settings

OPERATOR = "sim-operator"
START_CLOCK = 1_000_000.0  # the simulated wall clock's first reading (any positive value)


class SimClock:
    def __init__(self, t: float = START_CLOCK):
        self.t = t

    def __call__(self) -> float:
        return self.t


class NullRecorder:
    """The recorder port with nothing kept: the study scores come from the simulated world."""

    def __init__(self) -> None:
        self._ids = itertools.count(1)

    def telemetry(self, *args) -> None:
        pass

    def journal(self, items) -> None:
        return None

    def durable_future(self, fn) -> None:
        return None

    def new_decision_id(self) -> int:
        return next(self._ids)

    async def synced(self, entry) -> None:
        return None


class SimLink:
    """The server's end of the robot link: each command goes to the runtime; its ack is delivered later."""

    def __init__(self, clock: SimClock):
        self.clock, self.runtime = clock, None
        self.inbox: list = []  # acks and progress events, delivered by `deliver`
        self._seq = itertools.count(1)

    def make_command(self, action, otp=None):
        return new_command(action, sender="simstudy", seq=next(self._seq), command_id=uuid.uuid4().hex,
                           otp=otp, now=self.clock())  # fmt: skip

    def publish(self, command) -> None:
        self.inbox.append(self.runtime.handle_command(command))

    def deliver(self, live: LiveSession) -> None:
        inbox, self.inbox = self.inbox, []
        for message in inbox:
            if isinstance(message, CommandAck):
                live.on_ack(message)
            else:
                live.on_event(message)


class ProposalCounter:
    """The hub port: keeps each proposal's last status (the operator's work, the console's resolutions)."""

    def __init__(self) -> None:
        self.status: dict[str, ProposalStatus] = {}

    def publish(self, message) -> None:
        if isinstance(message, ProposalMsg):
            self.status[message.proposal.id] = message.proposal.status

    def counts(self) -> dict[str, int]:
        out = {f"proposals_{s.value.lower()}": 0 for s in ProposalStatus}
        for status in self.status.values():
            out[f"proposals_{status.value.lower()}"] += 1
        return out


def console_settings(config: StudyConfig, **overrides) -> Settings:
    """The console's default settings for the study's condition, with the study's proposal rules."""
    values = dict(database=":memory:", zenoh_enabled=False, scene_enabled=False, default_mode=config.condition,
                  proposal_min_confidence=config.min_confidence, proposal_rearm_p=config.rearm_p,
                  reject_cooldown_growth=config.cooldown_growth)  # fmt: skip
    return Settings(**{**values, **overrides})


def run_console_session(
    index: int, bundle: PolicyBundle, config: StudyConfig, seed: int = 0, personalise_config=None,
    settings: Settings | None = None,
) -> SessionResult:  # fmt: skip
    """One simulated participant's session with the console's LiveSession in the loop (auto or assist);
    `settings` replaces `console_settings(config)` (e.g. another grace period)."""
    if config.condition not in ("auto", "assist"):
        raise ValueError(f"the console loop runs auto or assist, not {config.condition!r}")
    if personalise_config is not None or config.personalise_every_min > 0:
        raise ValueError("online personalisation is not available in the console loop yet (use --own-loop)")
    return asyncio.run(_session(index, bundle, config, seed, settings or console_settings(config)))


async def _session(
    index: int, bundle: PolicyBundle, config: StudyConfig, seed: int, settings: Settings
) -> SessionResult:
    started = time.perf_counter()
    s = study_seed(seed, index)
    profile = ParticipantProfile.sample(np.random.default_rng([s, 0]), index)
    world = SimWorld(profile, s)
    clock = SimClock()
    link, hub = SimLink(clock), ProposalCounter()
    link.runtime = runtime = RobotRuntime(SimBackend(world), "sim", emit_event=link.inbox.append, clock=clock,
                                          monotonic=clock, heartbeat_timeout_s=float("inf"))  # fmt: skip
    live = LiveSession("sim", settings=settings, recorder=NullRecorder(), hub=hub,
                       policy=PolicyRunner(bundle, profile.code), link=link, clock=clock)  # fmt: skip
    live.on_alive(True)
    await live.acquire_lease(OPERATOR)
    rows = int(round(config.minutes * 60 / STEP_S))
    recorder = _Recorder(f"{profile.code}_study", rows)
    rng = np.random.default_rng([s, 9])
    operator = _AssistOperator(world, config, rng) if config.condition == "assist" else None
    actions = {"proposals": 0, "approved": 0, "otp_changed": 0, "rejected": 0, "manual": 0, "timeouts": 0,
               "answer_too_late": 0, "arms": 0}  # fmt: skip
    answering: str | None = None  # the proposal the assist operator is looking at
    waiting: tuple[DecisionPoint | None, float] = (None, 0.0)
    for _ in range(rows):
        frame = world.pose()
        recorder.add(world, frame)
        for state, pose in runtime.outgoing():
            live.on_state(state)
            live.on_pose(pose)
        live.tick(clock())
        await asyncio.sleep(0)  # the auto-execution task runs
        link.deliver(live)
        p = (
            live.proposal
            if live.proposal is not None and live.proposal.status == ProposalStatus.PENDING
            else None
        )
        if p is not None and p.id != answering:
            actions["proposals"] += 1
        point = _point(live)
        if operator is not None:
            if answering is not None and (p is None or p.id != answering):
                operator.pending = None  # the console resolved it (expiry, supersession) before the answer
            answering = p.id if p is not None else None
            if p is not None and operator.pending is None:
                operator.propose(p.decision_point.value, p.otp, world.t)
            await _assist_answer(live, operator, p, point, world.t, actions)
        else:
            answering = p.id if p is not None else None
            if live.armed_at is None and world.participant.visible_cue(world.t) is not None:
                await live.arm(OPERATOR)  # the operator sees the participant is ready
                actions["arms"] += 1
        if point is not None and point != DecisionPoint.START_EPISODE and live.proposal is None:
            if waiting[0] != point:
                waiting = (point, world.t)
            elif world.t - waiting[1] > config.patience_s:  # nobody else rescues a participant left waiting
                if await _manual(live, point, world.otp, operator):
                    actions["timeouts"] += 1
                waiting = (None, world.t)
        else:
            waiting = (None, world.t)
        runtime.tick(STEP_S)
        clock.t += STEP_S
    actions.update(hub.counts())
    return _result(
        profile.code, config, world, recorder, actions, [bundle.version], time.perf_counter() - started
    )


def _point(live: LiveSession) -> DecisionPoint | None:
    """The decision the robot waits for, as the console judges it (None while a command runs)."""
    return decision_point(live.state) if live.state is not None and live.running_command is None else None


async def _manual(live: LiveSession, point: DecisionPoint, otp, operator: _AssistOperator | None) -> bool:
    try:
        await live.manual(OPERATOR, PRIMITIVE_FOR_DECISION[point], otp)
    except ActionError:
        return False
    if operator is not None and point == DecisionPoint.TRANSFER_COMPLETE:
        operator.learned()  # after a transfer the operator has seen the participant's side
    return True


async def _assist_answer(live: LiveSession, operator: _AssistOperator, p, point, t: float, actions) -> None:
    answer = operator.step(t, point.value if point is not None else None)
    if answer is None:
        return
    action, _, otp, _shown = answer
    if action == "manual":
        actions["manual"] += int(await _manual(live, point, otp, operator))
        return
    if p is None:
        actions["answer_too_late"] += 1
        return
    try:
        if action == "reject":
            await live.reject(OPERATOR, p.id)
            actions["rejected"] += 1
            return
        await live.approve(OPERATOR, p.id, otp)
    except ActionError:
        actions["answer_too_late"] += 1
        return
    actions["approved" if action == "approve" else "otp_changed"] += 1
    if p.decision_point == DecisionPoint.TRANSFER_COMPLETE:
        operator.learned()
