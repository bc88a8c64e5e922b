"""The report's tables, computed from `SessionRecord`s alone (no SQLite): each is a `Table` of plain rows.

Definitions (docs/REPORT.md):
- bad %: episodes the observer labelled BAD / episodes with a quality label.
- handover types and OTP share: % of the episodes that have one.
- episode length and pauses: means over the episodes that have them, s.
- OTP accuracy by fifth: episodes ranked in each session and cut into fifths; in each, the share of
  operator decisions on a proposal with an OTP where the operator kept the policy's OTP.
- timing error: for each primitive the operator started (approve, OTP change, manual), the first proposal
  of that primitive in the same episode since its previous start, minus the operator's time (negative =
  the policy was earlier); none = missed. An APPROACH (proposed or started) belongs to the episode it
  starts, the next one to begin.
- workload: proposals, approvals, rejections, vetoes, OTP corrections, manual primitives, expired
  proposals, reaction times (proposal shown -> operator acted).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from policy.fact_schema import HandoverType, Otp
from policy.vocabulary import DecisionAction
from server.api_models import ProposalStatus
from server.report.record import EpisodeRecord, SessionRecord

OTPS = tuple(Otp.texts())
TYPES = tuple(HandoverType.texts())
ERRORS = ("timing_early", "timing_late", "wrong_location", "no_reaction", "other")
FIFTHS = 5
OPERATOR_STARTS = (DecisionAction.APPROVE, DecisionAction.CHANGE_OTP, DecisionAction.MANUAL)
GROUPINGS: dict[str, Callable[[SessionRecord], str]] = {
    "session": lambda s: str(s.id),
    "participant": lambda s: s.participant,
    "condition": lambda s: s.condition,
}


@dataclass
class Table:
    name: str  # file stem: sessions.csv, ...
    title: str
    columns: list[str]
    rows: list[dict] = field(default_factory=list)

    def as_dict(self) -> dict:
        return {"name": self.name, "title": self.title, "columns": self.columns, "rows": self.rows}


def pct(part: int, whole: int) -> float | None:
    return 100.0 * part / whole if whole else None


def mean(values: Sequence[float]) -> float | None:
    return float(np.mean(values)) if len(values) else None


def median(values: Sequence[float]) -> float | None:
    return float(np.median(values)) if len(values) else None


def groups_of(sessions: Sequence[SessionRecord], by: str) -> dict[str, list[SessionRecord]]:
    key = GROUPINGS[by]
    out: dict[str, list[SessionRecord]] = {}
    for s in sessions:
        out.setdefault(key(s), []).append(s)
    return out


# ------------------------------------------------------------ the paper's user-study table


def study_row(sessions: Sequence[SessionRecord]) -> dict:
    episodes: list[EpisodeRecord] = [e for s in sessions for e in s.episodes]
    rated = [e for e in episodes if e.quality is not None]
    typed = [e for e in episodes if e.handover_type in TYPES]
    with_otp = [e for e in episodes if e.otp in OTPS]
    types, otps = Counter(e.handover_type for e in typed), Counter(e.otp for e in with_otp)
    values = lambda name: [getattr(e, name) for e in episodes if getattr(e, name) is not None]  # noqa: E731
    return {
        "sessions": len(sessions),
        "episodes": len(episodes),
        "labelled": len(rated),
        "bad_pct": pct(sum(e.quality == "BAD" for e in rated), len(rated)),
        **{f"type_{t.lower().replace(' ', '_')}_pct": pct(types[t], len(typed)) for t in TYPES},
        **{f"otp_{o.lower()}_pct": pct(otps[o], len(with_otp)) for o in OTPS},
        "episode_length_s": mean(values("length_s")),
        "pause_work_s": mean(values("pause_work_s")),
        "pause_storage_s": mean(values("pause_storage_s")),
    }


def study_table(sessions: Sequence[SessionRecord], by: str) -> Table:
    rows = [{by: key, **study_row(group)} for key, group in groups_of(sessions, by).items()]
    columns = [by, *study_row([]).keys()]
    return Table(f"study_by_{by}", f"User-study table by {by}", columns, rows)


# ------------------------------------------------------------ OTP accuracy by fifth of the episodes


def fifth_of(rank: int, count: int) -> int:
    """Which fifth (0-4) the episode at `rank` (0-based) of `count` episodes falls in."""
    return rank * FIFTHS // count


def otp_by_fifth(sessions: Sequence[SessionRecord]) -> tuple[list[int], list[int]]:
    """(kept, decided) per fifth: operator decisions on an OTP proposal, and those keeping its OTP."""
    kept, decided = [0] * FIFTHS, [0] * FIFTHS
    for s in sessions:
        ranks = {e.number: rank for rank, e in enumerate(s.episodes)}
        for d in s.decisions:
            if d.action not in OPERATOR_STARTS or d.proposal_id is None or d.proposed_otp is None:
                continue
            if d.executed_otp is None:
                continue
            episode = s.episode_of(d.time_s, d.executed_primitive or d.proposed_primitive)
            if episode is None:
                continue
            f = fifth_of(ranks[episode], len(s.episodes))
            decided[f] += 1
            kept[f] += int(d.proposed_otp == d.executed_otp)
    return kept, decided


def otp_fifths_table(sessions: Sequence[SessionRecord], by: str = "condition") -> Table:
    rows = []
    for key, group in groups_of(sessions, by).items():
        kept, decided = otp_by_fifth(group)
        rows.append(
            {
                by: key,
                **{f"fifth_{i + 1}_pct": pct(kept[i], decided[i]) for i in range(FIFTHS)},
                "decisions": sum(decided),
            }
        )
    columns = [by, *(f"fifth_{i + 1}_pct" for i in range(FIFTHS)), "decisions"]
    return Table(
        "otp_by_fifth",
        f"OTP accuracy (operator kept the policy's OTP) by fifth of episodes, by {by}",
        columns,
        rows,
    )


# ------------------------------------------------------------ the policy's timing against the operator


@dataclass
class TimingError:
    session: int
    episode: int | None
    primitive: str
    operator_time_s: float
    error_s: float | None  # policy minus operator; None = the policy never proposed it (missed)


def timing_errors(session: SessionRecord) -> list[TimingError]:
    out: list[TimingError] = []
    since: dict[tuple[int | None, str], float] = {}  # (episode, primitive) -> time of its previous start
    for d in session.decisions:
        if d.action not in OPERATOR_STARTS or d.actor == "policy" or not d.executed_primitive:
            continue
        episode, primitive = session.episode_of(d.time_s, d.executed_primitive), d.executed_primitive
        start = since.get((episode, primitive), -np.inf)  # the episode itself bounds the first one
        candidates = [
            p.time_s
            for p in session.proposals
            if p.primitive == primitive
            and p.time_s >= start - 1e-9
            and session.episode_of(p.time_s, primitive) == episode
        ]
        out.append(
            TimingError(
                session.id, episode, primitive, d.time_s, (min(candidates) - d.time_s) if candidates else None
            )
        )
        since[(episode, primitive)] = d.time_s + 1e-6
    return out


def timing_table(sessions: Sequence[SessionRecord], by: str = "condition") -> Table:
    rows = []
    for key, group in groups_of(sessions, by).items():
        errors = [t for s in group for t in timing_errors(s)]
        for primitive in sorted({t.primitive for t in errors}):
            mine = [t for t in errors if t.primitive == primitive]
            seen = [t.error_s for t in mine if t.error_s is not None]
            rows.append(
                {
                    by: key,
                    "primitive": primitive,
                    "operator_starts": len(mine),
                    "missed": len(mine) - len(seen),
                    "median_error_s": median(seen),
                    "mean_error_s": mean(seen),
                    "p10_error_s": float(np.quantile(seen, 0.1)) if seen else None,
                    "p90_error_s": float(np.quantile(seen, 0.9)) if seen else None,
                }
            )
    columns = [
        by,
        "primitive",
        "operator_starts",
        "missed",
        "median_error_s",
        "mean_error_s",
        "p10_error_s",
        "p90_error_s",
    ]
    return Table(
        "timing", f"Policy timing against the operator (policy minus operator, s), by {by}", columns, rows
    )


# ------------------------------------------------------------ operator workload


def workload_row(sessions: Sequence[SessionRecord]) -> dict:
    actions = Counter(d.action for s in sessions for d in s.decisions if d.actor != "policy")
    statuses = Counter(p.status for s in sessions for p in s.proposals)
    reactions = [
        d.reaction_time_s
        for s in sessions
        for d in s.decisions
        if d.reaction_time_s is not None and d.actor != "policy"
    ]
    minutes = sum(s.duration_s for s in sessions) / 60.0
    proposals = sum(len(s.proposals) for s in sessions)
    return {
        "proposals": proposals,
        "proposals_per_min": proposals / minutes if minutes > 0 else None,
        "approvals": actions[DecisionAction.APPROVE],
        "otp_corrections": actions[DecisionAction.CHANGE_OTP],
        "rejections": actions[DecisionAction.REJECT],
        "vetoes": actions[DecisionAction.VETO],
        "manual": actions[DecisionAction.MANUAL],
        "expired": statuses[ProposalStatus.EXPIRED],
        "auto_executed": sum(1 for s in sessions for d in s.decisions if d.actor == "policy"),
        "reaction_median_s": median(reactions),
        "reaction_mean_s": mean(reactions),
    }


def workload_table(sessions: Sequence[SessionRecord], by: str) -> Table:
    rows = [{by: key, **workload_row(group)} for key, group in groups_of(sessions, by).items()]
    return Table(f"workload_by_{by}", f"Operator workload by {by}", [by, *workload_row([]).keys()], rows)


# ------------------------------------------------------------ observer error categories and models


def observer_errors_table(sessions: Sequence[SessionRecord], by: str = "condition") -> Table:
    rows = []
    for key, group in groups_of(sessions, by).items():
        episodes = [e for s in group for e in s.episodes]
        counts = Counter(err for e in episodes for err in e.errors)
        rows.append(
            {
                by: key,
                "episodes": len(episodes),
                "unlabelled": sum(not e.labelled for e in episodes),
                **{err: counts[err] for err in ERRORS},
            }
        )
    return Table(
        "observer_errors",
        f"Observer error categories (episodes), by {by}",
        [by, "episodes", "unlabelled", *ERRORS],
        rows,
    )


def models_table(sessions: Sequence[SessionRecord]) -> Table:
    rows = [
        {
            "session": s.id,
            "participant": s.participant,
            "condition": s.condition,
            "model_version": v,
            "predictions": n,
        }
        for s in sessions
        for v, n in s.model_versions.items()
    ]
    return Table(
        "models",
        "Model versions in use",
        ["session", "participant", "condition", "model_version", "predictions"],
        rows,
    )


def all_tables(sessions: Sequence[SessionRecord]) -> list[Table]:
    return [
        *(study_table(sessions, by) for by in GROUPINGS),
        otp_fifths_table(sessions),
        timing_table(sessions),
        *(workload_table(sessions, by) for by in ("session", "condition")),
        observer_errors_table(sessions),
        models_table(sessions),
    ]
