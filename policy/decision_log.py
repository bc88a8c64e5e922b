"""A session's decision log as plain data: what the robot did and saw, and what the operator decided.

This is what retraining, shadow evaluation and personalisation read. It holds
no database handles: `server/training_data.py` builds it from the study
record, and a FACT file with no decisions is a log too (every key time in its
robot state was an operator's choice).

Times are session seconds, as in FACT's `time (s)`.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np

from policy.fact_session import FactSession
from policy.vocabulary import DECISION_FOR_PRIMITIVE, DecisionPoint

_POINTS = frozenset(p.value for p in DecisionPoint)


@dataclass(frozen=True)
class LoggedDecision:
    """One row of the `decisions` table, reduced to what labelling needs."""

    time_s: float  # when the operator (or the auto-mode policy) acted
    action: str  # a DecisionAction value: approve, change_otp, reject, veto, expire, manual, hold, ...
    decision_point: str | None = None  # a DecisionPoint value
    proposed_primitive: str | None = None
    proposed_otp: str | None = None
    executed_primitive: str | None = None
    executed_otp: str | None = None
    proposal_id: str | None = None
    proposal_time_s: float | None = None  # when the proposal was made (the policy's "go" moment)

    @property
    def point(self) -> str | None:
        """The decision point, inferred from the primitive when the row does not say."""
        if self.decision_point in _POINTS:
            return self.decision_point
        point = DECISION_FOR_PRIMITIVE.get(self.executed_primitive or self.proposed_primitive or "")
        return point.value if point is not None else None

    @property
    def policy_time_s(self) -> float:
        """The moment the policy's proposal refers to (falls back to the action time)."""
        return self.proposal_time_s if self.proposal_time_s is not None else self.time_s


@dataclass(frozen=True)
class EpisodeLabel:
    """The observer's newest label of one episode."""

    episode: int
    quality: str | None = None  # GOOD, BAD, NEUTRAL
    errors: tuple[str, ...] = ()  # timing_early, timing_late, wrong_location, no_reaction, other


@dataclass
class DecisionLog:
    session: FactSession  # pose and robot state; key times in it are what was executed
    decisions: list[LoggedDecision] = field(default_factory=list)
    annotations: dict[int, EpisodeLabel] = field(default_factory=dict)
    participant: str = ""
    session_ref: str = ""  # how the study record names it (e.g. "db:12"), for bundle provenance
    model_version: str | None = None  # the model that was deployed while it was recorded

    @property
    def name(self) -> str:
        return self.session_ref or self.session.name

    def row_at(self, time_s: float) -> int:
        """The FACT row at (or just before) a session time."""
        row = int(np.searchsorted(self.session.time, time_s, side="right")) - 1
        return min(max(row, 0), len(self.session) - 1)

    def quality_of(self, episode: int) -> str | None:
        label = self.annotations.get(int(episode))
        return label.quality if label else None


def logs_from_sessions(sessions: Iterable[FactSession]) -> list[DecisionLog]:
    """FACT sessions without a decision log (e.g. the public dataset): the robot state is the only label."""
    return [DecisionLog(session=s, participant=s.name.split("_", 1)[0]) for s in sessions]
