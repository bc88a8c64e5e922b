"""One simulated auto or assist session through the console itself: the real `LiveSession` on a simulated clock.

The proposals, grace period, expiry, cooldown, rejection hysteresis,
confidence floor, stale-prediction rule and arming are
`server.live.LiveSession`'s, not a copy. Around it, per 0.1 s step:

- the robot is the real `robot_bridge.runtime.RobotRuntime` over the simulated
  world (`robot_bridge.sim.backend.SimBackend`), fed through a `CommandLink`
  whose `publish` hands each command to the runtime; acks and progress events
  come back to the session after the command's send returns, as they would
  over Zenoh;
- time is one simulated clock given to the session, the runtime and the commands;
- nothing goes to a database (`NullRecorder`); the FACT rows the scores and the
  online personalisation need are kept by `StudyRecorder`, the proposals and
  decisions the console published by `ConsoleLog` (the hub port);
- a simulated operator holds the lease. Auto mode: it arms autonomy when the
  participant first shows a cue (ready), re-arms if the console disarmed, and
  commands the primitive by hand after `patience_s` at the participant with
  nothing happening (counted as timeouts; at the OTP counted from the
  participant's withdrawal, not while they are still taking the object). Assist mode: `AssistOperator`
  answers each proposal after a reaction time (approve, change the OTP,
  reject) and commands a primitive by hand when a cue goes unanswered;
- with `personalise_every_min` or `personalise_after_episodes`, the OTP
  classifier is adapted from the session so far and hot-swapped into the
  session by the console's own `hot_swap` (`server.studies.online`); each
  episode records the model version in force when it began.
"""

from __future__ import annotations

import asyncio
import itertools
import time
import uuid
from collections.abc import Callable

import numpy as np

from policy.bundle import PolicyBundle
from policy.decision_log import LoggedDecision
from policy.runner import PolicyRunner
from policy.vocabulary import (
    DECISION_FOR_PRIMITIVE,
    NEEDS_OTP,
    PRIMITIVE_FOR_DECISION,
    STEP_S,
    DecisionAction,
    DecisionPoint,
    Primitive,
)
from robot_bridge.protocol import CommandAck, new_command
from robot_bridge.runtime import RobotRuntime
from robot_bridge.sim.backend import SimBackend
from server.api_models import DecisionMsg, ProposalMsg, ProposalStatus
from server.control import ActionError
from server.hot_swap import hot_swap
from server.live import LiveSession
from server.live_episodes import decision_point
from server.settings import Settings
from server.studies.assist_operator import AssistOperator
from server.studies.online import OnlinePersonalisation
from server.studies.session import SessionResult, StudyConfig, StudyRecorder, session_result, study_world

OPERATOR = "sim-operator"
START_CLOCK = 1_000_000.0  # the simulated wall clock's first reading (any positive value)


class SimClock:
    def __init__(self, t: float = START_CLOCK):
        self.t = t

    def __call__(self) -> float:
        return self.t

    @property
    def session_s(self) -> float:
        """Seconds since the session began (the world's and the FACT rows' time)."""
        return self.t - START_CLOCK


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
        return new_command(
            action,
            sender="simstudy",
            seq=next(self._seq),
            command_id=uuid.uuid4().hex,
            otp=otp,
            now=self.clock(),
        )

    def publish(self, command) -> None:
        self.inbox.append(self.runtime.handle_command(command))

    def deliver(self, live: LiveSession) -> None:
        inbox, self.inbox = self.inbox, []
        for message in inbox:
            if isinstance(message, CommandAck):
                live.on_ack(message)
            else:
                live.on_event(message)


class ConsoleLog:
    """The hub port: each proposal's last status (the console's resolutions) and the decisions the console
    published, as the decision log retraining reads (`policy.decision_log.LoggedDecision`)."""

    def __init__(self, clock: SimClock, episode: Callable[[], int]):
        self.clock, self.episode = clock, episode
        self.status: dict[str, ProposalStatus] = {}
        self._proposals: dict[str, tuple[DecisionPoint, float]] = {}  # id -> decision point, session time
        self.decisions: list[LoggedDecision] = []
        self.starts: list[
            tuple[float, DecisionPoint, int]
        ] = []  # APPROACH / REACH sent: time, point, episode

    def publish(self, message) -> None:
        if isinstance(message, ProposalMsg):
            p = message.proposal
            self.status[p.id] = p.status
            self._proposals.setdefault(p.id, (p.decision_point, p.created_at - START_CLOCK))
        elif isinstance(message, DecisionMsg):
            self._decided(message.decision)

    def _decided(self, d) -> None:
        point, proposed_at = self._proposals.get(d.proposal_id or "", (None, None))
        primitive = _primitive(d.executed_primitive)
        if point is None and primitive is not None:
            point = DECISION_FOR_PRIMITIVE.get(primitive)  # a manual primitive: its decision point
        t = d.created_at - START_CLOCK
        decision = LoggedDecision(
            time_s=t,
            action=str(d.action),
            decision_point=point.value if point else None,
            proposed_primitive=d.proposed_primitive,
            proposed_otp=d.proposed_otp,
            executed_primitive=d.executed_primitive,
            executed_otp=d.executed_otp,
            proposal_id=d.proposal_id,
            proposal_time_s=proposed_at,
        )
        self.decisions.append(decision)
        if point is not None and primitive in NEEDS_OTP:
            self.starts.append((t, point, self.episode()))

    def counts(self) -> dict[str, int]:
        out = {f"proposals_{s.value.lower()}": 0 for s in ProposalStatus}
        for status in self.status.values():
            out[f"proposals_{status.value.lower()}"] += 1
        return out


def _primitive(name: str | None) -> Primitive | None:
    try:
        return Primitive(name)
    except ValueError:  # a control (HOLD, ESTOP...) or nothing executed
        return None


def console_settings(config: StudyConfig, **overrides) -> Settings:
    """The console's default settings for the study's condition, with the study's proposal rules."""
    values = dict(
        database=":memory:",
        zenoh_enabled=False,
        scene_enabled=False,
        default_mode=config.condition,
        proposal_min_confidence=config.min_confidence,
        proposal_rearm_p=config.rearm_p,
        reject_cooldown_growth=config.cooldown_growth,
    )
    return Settings(**{**values, **overrides})


def run_console_session(
    index: int,
    bundle: PolicyBundle,
    config: StudyConfig,
    seed: int = 0,
    personalise_config=None,
    settings: Settings | None = None,
) -> SessionResult:
    """One simulated participant's session with the console's LiveSession in the loop (auto or assist);
    `settings` replaces `console_settings(config)` (e.g. another grace period); `personalise_config`
    (`policy.personalise.PersonaliseConfig`, else `config.personalise`) is used when the study personalises."""
    if config.condition not in ("auto", "assist"):
        raise ValueError(f"the console loop runs auto or assist, not {config.condition!r}")
    settings = settings or console_settings(config)
    return asyncio.run(_session(index, bundle, config, seed, settings, personalise_config))


async def _session(
    index: int, bundle: PolicyBundle, config: StudyConfig, seed: int, settings: Settings, personalise_config
) -> SessionResult:
    started = time.perf_counter()
    world, s = study_world(seed, index)
    code = world.profile.code
    clock = SimClock()
    link, hub = SimLink(clock), ConsoleLog(clock, lambda: world.episode)
    link.runtime = runtime = RobotRuntime(
        SimBackend(world),
        "sim",
        emit_event=link.inbox.append,
        clock=clock,
        monotonic=clock,
        heartbeat_timeout_s=float("inf"),
    )
    live = LiveSession(
        "sim",
        settings=settings,
        recorder=NullRecorder(),
        hub=hub,
        policy=PolicyRunner(bundle, code),
        link=link,
        clock=clock,
    )
    live.on_alive(True)
    await live.acquire_lease(OPERATOR)
    recorder = StudyRecorder(f"{code}_study", config.rows)
    operator = (
        AssistOperator(world, config, np.random.default_rng([s, 9])) if config.condition == "assist" else None
    )
    online = OnlinePersonalisation.for_study(bundle, config, personalise_config, code)
    actions = {
        "proposals": 0,
        "approved": 0,
        "otp_changed": 0,
        "rejected": 0,
        "manual": 0,
        "timeouts": 0,
        "answer_too_late": 0,
        "arms": 0,
        "hot_swaps": 0,
    }
    versions = [bundle.version]
    episode_versions: dict[int, str] = {}  # episode -> the model version when it began
    answering: str | None = None  # the proposal the assist operator is looking at
    waiting: tuple[DecisionPoint | None, float] = (None, 0.0)
    for _ in range(config.rows):
        frame = world.pose()
        recorder.add(world, frame)
        episode_versions.setdefault(world.episode, live.model_version)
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
                operator.propose(p.decision_point, p.otp, world.t)
            await _assist_answer(live, operator, p, point, world.t, actions)
        else:
            answering = p.id if p is not None else None
            if live.armed_at is None and world.participant.visible_cue(world.t) is not None:
                await live.arm(OPERATOR)  # the operator sees the participant is ready
                actions["arms"] += 1
        if (
            point is not None
            and point != DecisionPoint.START_EPISODE
            and live.proposal is None
            and _left_waiting(world, point)
        ):
            if waiting[0] != point:
                waiting = (point, world.t)
            elif world.t - waiting[1] > config.patience_s:  # nobody else rescues a participant left waiting
                if await _manual(live, point, world.otp, operator):
                    actions["timeouts"] += 1
                waiting = (None, world.t)
        else:
            waiting = (None, world.t)
        if online is not None and online.due(clock.session_s, len(world.outcomes)):
            adapted = online.adapt(recorder.so_far(), world, hub.decisions, hub.starts, auto=operator is None)
            if adapted is not None:
                hot_swap(live, adapted, by=OPERATOR)  # the console's own swap, on its loop
                versions.append(adapted.version)
                actions["hot_swaps"] += 1
        runtime.tick(STEP_S)
        clock.t += STEP_S
    actions.update(hub.counts())
    seconds = time.perf_counter() - started
    return session_result(config, world, recorder, actions, versions, seconds, episode_versions)


def _left_waiting(world, point: DecisionPoint) -> bool:
    """Whether the operator's patience runs: at the OTP only once the participant has withdrawn their hand
    (an operator does not pull the object away from someone still taking it), elsewhere always."""
    if point != DecisionPoint.TRANSFER_COMPLETE:
        return True
    cue = world.participant.visible_cue(world.t)
    return cue is not None and cue[0] == "transfer_complete"


def _point(live: LiveSession) -> DecisionPoint | None:
    """The decision the robot waits for, as the console judges it (None while a command runs)."""
    return decision_point(live.state) if live.state is not None and live.running_command is None else None


async def _manual(live: LiveSession, point: DecisionPoint, otp, operator: AssistOperator | None) -> bool:
    primitive: Primitive = PRIMITIVE_FOR_DECISION[point]
    try:
        await live.manual(OPERATOR, primitive, otp)
    except ActionError:
        return False
    if operator is not None and point == DecisionPoint.TRANSFER_COMPLETE:
        operator.learned()  # after a transfer the operator has seen the participant's side
    return True


async def _assist_answer(live: LiveSession, operator: AssistOperator, p, point, t: float, actions) -> None:
    answer = operator.step(t, point)
    if answer is None:
        return
    action, _, otp, _shown = answer
    if action == DecisionAction.MANUAL:
        actions["manual"] += int(await _manual(live, point, otp, operator))
        return
    if p is None:
        actions["answer_too_late"] += 1
        return
    try:
        if action == DecisionAction.REJECT:
            await live.reject(OPERATOR, p.id)
            actions["rejected"] += 1
            return
        await live.approve(OPERATOR, p.id, otp)
    except ActionError:
        actions["answer_too_late"] += 1
        return
    actions["approved" if action == DecisionAction.APPROVE else "otp_changed"] += 1
    if p.decision_point == DecisionPoint.TRANSFER_COMPLETE:
        operator.learned()
