"""Closed-loop simulated studies: the policy drives the simulated Fetch in front of simulated participants.

Each participant's session runs headless at 0.1 s steps, much faster than
real time. A `PolicyRunner` sees every pose frame with the decision point the
robot is at and decides:

- `auto`: a "go" starts the primitive at once (OTP from the OTP classifier);
- `assist`: a "go" becomes a proposal; a scripted operator answers after a
  human reaction time: approve (changing the OTP when it believes another
  side), or "not now" when it sees no cue; it commands a primitive by hand
  when the participant has been signalling and no proposal came;
- `teleop`: the synthesis teleoperator alone (the reference condition).

`interruptible=False` reproduces the published failure: once the retract
(AP3) starts the policy stops watching until the robot is back at the
storage desk, so a call made while it returns is answered only if repeated.
With interruptible primitives the policy keeps watching and acts on a call
seen during the return as soon as the robot is back.

`personalise_every_min` adapts the OTP classifier online (policy.personalise)
from the session so far, e.g. in the questionnaire pauses between stages, and
hot-swaps it into the runner. OTP labels come from the operator's corrections
(assist) or the observer, who sees which side the participant reached for (auto).

Participants are drawn from their own seed stream (`study_seed`), not the one
`synth` uses: `simstudy --seed 0` must not replay the sessions a model trained on
(`synth --seed 0` made the default bundle's data), as the paper's user study had
new participants.

Scores come from the simulated participant (robot_bridge.sim.outcomes):
interruptions, waits and wrong-side transfers make an episode BAD; episode
length and pauses are computed from the recorded robot state with the FACT
rules (policy.episodes).
"""

from __future__ import annotations

import tempfile
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from policy.bundle import PolicyBundle
from policy.decision_log import DecisionLog, LoggedDecision
from policy.episodes import summarise_episodes
from policy.fact_schema import Otp
from policy.fact_session import CATEGORY_INDEX, FactSession
from policy.runtime import PolicyRunner
from robot_bridge.primitives import Primitive
from robot_bridge.sim.fetch import Phase
from robot_bridge.sim.outcomes import DECISIONS
from robot_bridge.sim.participant import ParticipantProfile
from robot_bridge.sim.profile import otp_for_lateral
from robot_bridge.sim.teleoperator import ScriptedTeleoperator
from robot_bridge.sim.world import SimRefusal, SimWorld

STEP_S = 0.1
CONDITIONS = ("auto", "assist", "teleop")
_POINT_OF_PHASE = {Phase.AT_STORAGE: "START_EPISODE", Phase.AT_PARTICIPANT: "START_TRANSFER",
                   Phase.EXTENDED: "TRANSFER_COMPLETE"}  # fmt: skip
_PRIMITIVE_OF_POINT = {"START_EPISODE": Primitive.APPROACH, "START_TRANSFER": Primitive.REACH,
                       "TRANSFER_COMPLETE": Primitive.RETRACT}  # fmt: skip
_CUE_OF_POINT = {"START_EPISODE": "start_episode", "START_TRANSFER": "start_transfer",
                 "TRANSFER_COMPLETE": "transfer_complete"}  # fmt: skip
_RETURNING = (Primitive.RETRACT, Primitive.STORAGE_EXCHANGE)
_STUDY_STREAM = 7  # keeps study participants apart from synthesised (training) ones


def study_seed(seed: int, index: int) -> int:
    """The simulator seed of study participant `index` (another stream than synth's session_seed)."""
    return int(np.random.SeedSequence([seed, index, _STUDY_STREAM]).generate_state(1)[0])


@dataclass(frozen=True)
class StudyConfig:
    condition: str = "auto"
    minutes: float = 60.0
    interruptible: bool = True
    personalise_every_min: float = 0.0  # 0: no online personalisation
    latch_s: float = 6.0  # watching mode: a "go" for the next episode seen this recently counts on arrival
    patience_s: float = 30.0  # auto: at the participant with no "go" this long, the robot acts anyway
    reaction_median_s: float = 0.9  # assist operator: answering a proposal
    cue_perception_s: float = 0.5  # assist operator: a cue counts once it has been visible this long
    manual_after_s: float = 3.0  # assist operator: a cue this long with no proposal -> manual primitive
    otp_error_prob: float = 0.05  # assist operator's slips
    # The console's proposal rules (server/simstudy.py, the console loop only): settings
    # proposal_min_confidence, proposal_rearm_p, reject_cooldown_growth; the defaults are the console's.
    min_confidence: float = 0.0
    rearm_p: float = 0.0
    cooldown_growth: float = 1.0  # reject_cooldown_growth

    def __post_init__(self) -> None:
        if self.condition not in CONDITIONS:
            raise ValueError(f"unknown condition {self.condition!r}; expected one of {', '.join(CONDITIONS)}")
        if self.minutes <= 0:
            raise ValueError(f"minutes must be positive, got {self.minutes}")


@dataclass
class SessionResult:
    participant: str
    model_version: str
    condition: str
    episodes: int
    otp_correct: int
    bad: int
    interrupted: int
    waited: int
    wrong_side: int
    aborted: int
    types: dict[str, int]
    episode_length_s: list[float]
    pause_work_s: list[float]
    pause_storage_s: list[float]
    actions: dict[str, int] = field(
        default_factory=dict
    )  # proposals, approvals, rejections, manual, timeouts
    versions: list[str] = field(default_factory=list)  # model versions used, in order (hot swaps)
    # Each episode start: robot set off minus the participant's ready time, s (negative = early), and
    # whether it set off before they even began to wind down (still crafting: a false alarm, not anticipation).
    start_minus_ready_s: list[float] = field(default_factory=list)
    started_while_crafting: int = 0
    interruptions: dict[str, int] = field(default_factory=dict)  # episodes interrupted at each decision point
    seconds: float = 0.0

    def as_dict(self) -> dict:
        return asdict(self)


class _Recorder:
    """The FACT rows of the closed-loop session (robot state + pose), for summaries and personalisation."""

    def __init__(self, name: str, rows: int):
        self.session = FactSession.empty(name, rows)
        self.n = 0

    def add(self, world: SimWorld, frame: np.ndarray) -> None:
        snap, i, s = world.robot(), self.n, self.session
        s.episode[i] = snap.episode
        s.categories[i, CATEGORY_INDEX["status"]] = snap.status.code
        s.categories[i, CATEGORY_INDEX["arm status"]] = snap.arm_status.code
        s.categories[i, CATEGORY_INDEX["base status"]] = snap.base_status.code
        s.categories[i, CATEGORY_INDEX["handover status"]] = snap.otp.code if snap.otp is not None else -1
        s.pose[i] = frame.reshape(-1)
        self.n += 1

    def so_far(self) -> FactSession:
        s, n = self.session, self.n
        return FactSession(
            s.name, s.episode[:n].copy(), s.time[:n].copy(), s.categories[:n].copy(), s.numeric[:n].copy()
        )


class _AssistOperator:
    """Answers proposals like a person at the console: checks the participant's cue, sometimes corrects the OTP."""

    def __init__(self, world: SimWorld, config: StudyConfig, rng: np.random.Generator):
        self.world, self.config, self.rng = world, config, rng
        self.belief = 0.0
        self.pending: tuple[str, Otp | None, float, float] | None = None  # point, otp, shown at, answer at
        self.cue_since: dict[str, float] = {}

    def reaction(self) -> float:
        return self.config.reaction_median_s * float(self.rng.lognormal(0.0, 0.3))

    def propose(self, point: str, otp: Otp | None, t: float) -> None:
        if self.pending is None:
            self.pending = (point, otp, t, t + self.reaction())

    def believed_otp(self, point: str) -> Otp:
        plan = self.world.participant.plan
        noise = 0.3 if point == "START_EPISODE" else 0.12
        seen = plan.lateral + float(self.rng.normal(0.0, noise))
        weight = 0.6 if point == "START_EPISODE" else 0.3
        otp = otp_for_lateral(weight * self.belief + (1 - weight) * seen)
        if self.rng.random() < self.config.otp_error_prob:
            otp = Otp.MIDDLE if otp is not Otp.MIDDLE else Otp.LEFT
        return otp

    def step(self, t: float, point: str | None) -> tuple[str, str | None, Otp | None, float | None] | None:
        """(action, point, otp, proposal time) when the operator acts now, else None."""
        cue = self.world.participant.visible_cue(t)
        # Like the scripted teleoperator (cue onset + reaction), a person needs a moment to notice a cue;
        # without it an approval pending when the cue begins would go through the instant it begins.
        if cue is not None and t - cue[1] < self.config.cue_perception_s:
            cue = None
        cue_point = next((p for p, c in _CUE_OF_POINT.items() if cue and cue[0] == c), None)
        if self.pending is not None:
            p, proposed, shown, answer_at = self.pending
            if p != point:  # the robot moved on (e.g. a manual command): the proposal lapses
                self.pending = None
                return None
            if t < answer_at:
                return None
            self.pending = None
            if cue_point != p:
                return ("reject", p, None, shown)
            otp = self.believed_otp(p) if p != "TRANSFER_COMPLETE" else None
            action = (
                "change_otp"
                if otp is not None and proposed is not None and otp is not proposed
                else "approve"
            )
            return (action, p, otp if otp is not None else proposed, shown)
        if cue_point is not None and cue_point == point:
            since = self.cue_since.setdefault(cue_point, t)
            if t - since > self.config.manual_after_s + self.reaction():
                self.cue_since.pop(cue_point, None)
                otp = self.believed_otp(point) if point != "TRANSFER_COMPLETE" else None
                return ("manual", point, otp, None)
        else:
            self.cue_since.clear()
        return None

    def learned(self) -> None:
        """After a transfer the operator has seen the participant's side."""
        self.belief += 0.3 * (self.world.participant.plan.lateral - self.belief)


def _observer_corrections(world: SimWorld, log_starts: list[tuple[float, str, int]]) -> list[LoggedDecision]:
    """Auto mode: the observer labels each finished episode's side; a wrong side is an OTP correction."""
    out = []
    by_episode = {o.episode: o for o in world.outcomes}
    for t, point, episode in log_starts:
        outcome = by_episode.get(episode)
        if (
            outcome is not None
            and outcome.otp_used is not None
            and outcome.otp_used is not outcome.otp_preferred
        ):
            out.append(LoggedDecision(time_s=t, action="change_otp", decision_point=point,
                                      executed_otp=outcome.otp_preferred.value))  # fmt: skip
    return out


def run_session(
    index: int, bundle: PolicyBundle | None, config: StudyConfig, seed: int = 0, personalise_config=None
) -> SessionResult:
    """One simulated participant's whole session under `config` (bundle unused for `teleop`)."""
    started = time.perf_counter()
    s = study_seed(seed, index)
    profile = ParticipantProfile.sample(np.random.default_rng([s, 0]), index)
    world = SimWorld(profile, s)
    rows = int(round(config.minutes * 60 / STEP_S))
    recorder = _Recorder(f"{profile.code}_study", rows)
    teleop = ScriptedTeleoperator(world, s) if config.condition == "teleop" else None
    runner = PolicyRunner(bundle, profile.code) if bundle is not None and teleop is None else None
    operator = (
        _AssistOperator(world, config, np.random.default_rng([s, 9]))
        if config.condition == "assist"
        else None
    )
    actions = {"proposals": 0, "approved": 0, "otp_changed": 0, "rejected": 0, "manual": 0, "timeouts": 0,
               "acted_on_latched_call": 0, "hot_swaps": 0}  # fmt: skip
    versions = [bundle.version] if runner is not None else ["teleoperator"]
    decisions: list[LoggedDecision] = []
    starts: list[tuple[float, str, int]] = []
    latched_go: float | None = None
    waiting_since: tuple[str | None, float] = (None, 0.0)
    next_adapt = config.personalise_every_min * 60 if config.personalise_every_min > 0 else float("inf")
    returning_before = False

    def act(point: str, otp: Otp | None) -> bool:
        try:
            world.start_primitive(_PRIMITIVE_OF_POINT[point], otp if point != "TRANSFER_COMPLETE" else None)
        except SimRefusal:
            return False
        if point != "TRANSFER_COMPLETE":
            starts.append((world.t, point, world.episode))
        elif operator is not None:
            operator.learned()
        return True

    for _ in range(rows):
        t = world.t
        frame = world.pose()  # rendered once per step: the recorder and the runner see the same frame
        recorder.add(world, frame)
        if teleop is not None:
            teleop.step()
            world.step(STEP_S)
            continue
        running = world.fetch.running
        returning = (
            running is not None and running.primitive in _RETURNING or world.phase is Phase.AT_STORAGE_DESK
        )
        point = _POINT_OF_PHASE.get(world.phase) if running is None else None
        if returning and not config.interruptible:
            returning_before = True  # the published loop: blind until back at storage
        else:
            if returning_before and not config.interruptible:
                runner.reset()
                returning_before = False
            watch_point = "START_EPISODE" if returning else point
            step = runner.push(frame, t, watch_point)
            if returning and step.ready and step.go:
                latched_go = t
            if point is not None and step.ready:
                go = step.go or (
                    point == "START_EPISODE" and latched_go is not None and t - latched_go <= config.latch_s
                )
                if go and not step.go:
                    actions["acted_on_latched_call"] += 1
                otp = Otp(step.otp) if step.otp else None
                if go and operator is None:
                    if act(point, otp):
                        latched_go = None
                        decisions.append(LoggedDecision(time_s=t, action="approve", decision_point=point,
                                                        executed_otp=otp.value if otp else None))  # fmt: skip
                elif go and operator is not None and operator.pending is None:
                    operator.propose(point, otp, t)
                    actions["proposals"] += 1
                    latched_go = None  # a remembered call makes one proposal; a "not now" is not re-asked
        if operator is not None:
            answer = operator.step(t, point)
            if answer is not None:
                action, p, otp, shown = answer
                if action == "reject":
                    actions["rejected"] += 1
                    decisions.append(LoggedDecision(time_s=t, proposal_time_s=shown, action="reject", decision_point=p,
                                                    proposal_id=f"p{len(decisions)}"))  # fmt: skip
                elif act(p, otp):
                    latched_go = None
                    key = {"approve": "approved", "change_otp": "otp_changed", "manual": "manual"}[action]
                    actions[key] += 1
                    decisions.append(LoggedDecision(
                        time_s=t, proposal_time_s=shown, action=action, decision_point=p,
                        executed_otp=otp.value if otp else None,
                        proposal_id=None if action == "manual" else f"p{len(decisions)}"))  # fmt: skip
        # Nobody else will rescue a participant the policy ignores: act after a long wait (counted).
        if point is not None and point != "START_EPISODE":
            if waiting_since[0] != point:
                waiting_since = (point, t)
            elif t - waiting_since[1] > config.patience_s:
                if act(point, world.otp):
                    actions["timeouts"] += 1
                waiting_since = (None, t)
        else:
            waiting_since = (None, t)
        if t >= next_adapt and runner is not None and personalise_config is not None:
            adapted = _adapt(
                bundle, recorder, world, decisions, starts, operator is None, personalise_config, profile.code
            )
            if adapted is not None:
                runner.set_bundle(adapted)
                versions.append(adapted.version)
                actions["hot_swaps"] += 1
            next_adapt += config.personalise_every_min * 60
        world.step(STEP_S)
    return _result(profile.code, config, world, recorder, actions, versions, time.perf_counter() - started)


def _adapt(
    base, recorder, world, decisions, starts, auto, personalise_config, participant
) -> PolicyBundle | None:
    from policy.personalise import personalise_bundle

    session = recorder.so_far()
    corrections = (
        _observer_corrections(world, starts) if auto else [d for d in decisions if d.action != "approve"]
    )
    finished = {o.episode for o in world.outcomes}
    if len(finished) < 3:
        return None
    log = DecisionLog(session, corrections, participant=participant)
    with tempfile.TemporaryDirectory(prefix="hc-personal-") as tmp:
        out = Path(tmp) / "bundle"
        bundle = personalise_bundle(base, [log], out, participant, [max(finished) + 1], personalise_config)
        return bundle  # weights are held in memory; the folder is not needed after loading


def _result(code, config, world, recorder, actions, versions, seconds) -> SessionResult:
    outcomes = world.outcomes
    summaries = [
        e for e in summarise_episodes(recorder.so_far()) if e.number in {o.episode for o in outcomes}
    ]
    types: dict[str, int] = {}
    for o in outcomes:
        types[o.type.value] = types.get(o.type.value, 0) + 1
    scored = {o.episode for o in outcomes}
    interruptions = {name: sum(name in o.interruptions for o in outcomes) for name in DECISIONS}
    starts = [p.start for p in world.participant.plans if p.episode in scored and p.start.action is not None]
    return SessionResult(
        participant=code, model_version=versions[0], condition=config.condition, episodes=len(outcomes),
        otp_correct=sum(1 for o in outcomes if o.otp_used is not None and not o.wrong_side),
        bad=sum(1 for o in outcomes if o.quality.value == "BAD"),
        interrupted=sum(o.interrupted for o in outcomes), waited=sum(o.waited for o in outcomes),
        wrong_side=sum(o.wrong_side for o in outcomes), aborted=sum(o.aborted for o in outcomes), types=types,
        episode_length_s=[e.length_s for e in summaries], pause_work_s=[e.pause_work_s for e in summaries],
        pause_storage_s=[e.pause_storage_s for e in summaries], actions=actions, versions=versions,
        start_minus_ready_s=[round(d.action - d.ready, 2) for d in starts],
        started_while_crafting=sum(1 for d in starts if d.action < d.prep_onset), interruptions=interruptions,
        seconds=seconds,
    )  # fmt: skip
