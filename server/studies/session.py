"""One simulated study session: its settings, its scores, the FACT rows it keeps, and how they are scored.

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

from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from policy.episodes import summarise_episodes
from policy.fact_session import CATEGORY_INDEX, FactSession
from policy.vocabulary import STEP_S
from robot_bridge.sim.outcomes import DECISIONS
from robot_bridge.sim.participant import ParticipantProfile
from robot_bridge.sim.world import SimWorld

if TYPE_CHECKING:
    from policy.personalise import PersonaliseConfig

CONDITIONS = ("auto", "assist", "teleop")
_STUDY_STREAM = 7  # keeps study participants apart from synthesised (training) ones


def study_seed(seed: int, index: int) -> int:
    """The simulator seed of study participant `index` (another stream than synth's session_seed)."""
    return int(np.random.SeedSequence([seed, index, _STUDY_STREAM]).generate_state(1)[0])


def study_world(seed: int, index: int) -> tuple[SimWorld, int]:
    """Study participant `index`'s simulated world, and its seed."""
    s = study_seed(seed, index)
    return SimWorld(ParticipantProfile.sample(np.random.default_rng([s, 0]), index), s), s


@dataclass(frozen=True)
class StudyConfig:
    condition: str = "auto"
    minutes: float = 60.0
    personalise_every_min: float = 0.0  # 0: no online personalisation (server.studies.online)
    personalise_after_episodes: int = 0  # adapt after every N-th finished episode instead (0: off)
    # the adaptation's settings (policy.personalise.PersonaliseConfig); None: server.studies.online's default
    personalise: PersonaliseConfig | None = None
    patience_s: float = 30.0  # at the participant with nothing happening this long, the operator acts by hand
    reaction_median_s: float = 0.9  # assist operator: answering a proposal
    cue_perception_s: float = 0.5  # assist operator: a cue counts once it has been visible this long
    manual_after_s: float = 3.0  # assist operator: a cue this long with no proposal -> manual primitive
    otp_error_prob: float = 0.05  # assist operator's slips
    # The console's proposal rules (settings proposal_min_confidence, proposal_rearm_p,
    # reject_cooldown_growth); the defaults are the console's.
    min_confidence: float | None = None  # None: the bundle's recommended floor
    rearm_p: float = 0.0
    cooldown_growth: float = 1.0

    def __post_init__(self) -> None:
        if self.condition not in CONDITIONS:
            raise ValueError(f"unknown condition {self.condition!r}; expected one of {', '.join(CONDITIONS)}")
        if self.minutes <= 0:
            raise ValueError(f"minutes must be positive, got {self.minutes}")
        if self.personalise_every_min < 0:
            raise ValueError(
                f"personalise every must be 0 (off) or positive, got {self.personalise_every_min}"
            )
        if isinstance(self.personalise_after_episodes, bool) or not isinstance(
            self.personalise_after_episodes, int
        ):
            raise ValueError(
                f"personalise after episodes must be a whole number, got {self.personalise_after_episodes!r}"
            )
        if self.personalise_after_episodes < 0:
            raise ValueError(
                f"personalise after episodes must be 0 (off) or positive, got {self.personalise_after_episodes}"
            )
        if self.personalise_every_min > 0 and self.personalise_after_episodes > 0:
            raise ValueError("personalise every MIN minutes or after every N episodes, not both")

    @property
    def personalises(self) -> bool:
        """Whether the OTP classifier is adapted online during the session (either schedule)."""
        return self.personalise_every_min > 0 or self.personalise_after_episodes > 0

    @property
    def rows(self) -> int:
        """Steps (FACT rows) in one session."""
        return int(round(self.minutes * 60 / STEP_S))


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
    # proposals, approved, otp_changed, rejected, manual, timeouts, hot_swaps, arms, answer_too_late and the
    # console's resolutions (proposals_executed, proposals_rejected, ...)
    actions: dict[str, int] = field(default_factory=dict)
    versions: list[str] = field(default_factory=list)  # model versions used, in order (hot swaps)
    # Each episode start: robot set off minus the participant's ready time, s (negative = early), and
    # whether it set off before they even began to wind down (still crafting: a false alarm, not anticipation).
    start_minus_ready_s: list[float] = field(default_factory=list)
    started_while_crafting: int = 0
    interruptions: dict[str, int] = field(default_factory=dict)  # episodes interrupted at each decision point
    seconds: float = 0.0
    # Each scored episode in order: number, BAD, wrong side, the OTPs used and preferred, and the model version
    # in force when it began (what online personalisation changes; by fifth in server.studies.report)
    episode_log: list[dict] = field(default_factory=list)

    def as_dict(self) -> dict:
        return asdict(self)


class StudyRecorder:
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


def session_result(
    config: StudyConfig,
    world: SimWorld,
    recorder: StudyRecorder,
    actions: dict,
    versions: list[str],
    seconds: float,
    episode_versions: dict[int, str] | None = None,
) -> SessionResult:
    """Score a finished session from the simulated participant's outcomes and the recorded rows;
    `episode_versions`: episode number -> the model version in force when it began (default: `versions[0]`)."""
    outcomes = world.outcomes
    scored = {o.episode for o in outcomes}
    summaries = [e for e in summarise_episodes(recorder.so_far()) if e.number in scored]
    types: dict[str, int] = {}
    for o in outcomes:
        types[o.type.value] = types.get(o.type.value, 0) + 1
    starts = [p.start for p in world.participant.plans if p.episode in scored and p.start.action is not None]
    return SessionResult(
        participant=world.participant.profile.code,
        model_version=versions[0],
        condition=config.condition,
        episodes=len(outcomes),
        otp_correct=sum(1 for o in outcomes if o.otp_used is not None and not o.wrong_side),
        bad=sum(1 for o in outcomes if o.quality.value == "BAD"),
        interrupted=sum(o.interrupted for o in outcomes),
        waited=sum(o.waited for o in outcomes),
        wrong_side=sum(o.wrong_side for o in outcomes),
        aborted=sum(o.aborted for o in outcomes),
        types=types,
        episode_length_s=[e.length_s for e in summaries],
        pause_work_s=[e.pause_work_s for e in summaries],
        pause_storage_s=[e.pause_storage_s for e in summaries],
        actions=actions,
        versions=versions,
        start_minus_ready_s=[round(d.action - d.ready, 2) for d in starts],
        started_while_crafting=sum(1 for d in starts if d.action < d.prep_onset),
        interruptions={name: sum(name in o.interruptions for o in outcomes) for name in DECISIONS},
        seconds=seconds,
        episode_log=[
            {
                "episode": o.episode,
                "bad": o.quality.value == "BAD",
                "wrong_side": o.wrong_side,
                "otp_used": o.otp_used.value if o.otp_used is not None else None,
                "otp_preferred": o.otp_preferred.value,
                "version": (episode_versions or {}).get(o.episode, versions[0]),
            }
            for o in outcomes
        ],
    )
