"""Shadow evaluation: replay logged sessions through any bundle and compare with the operator.

Each session's rows are pushed through a `PolicyRunner` exactly as the live
server would, with the decision point the robot state implies:

- START_EPISODE while the robot waits at the storage desk before an approach,
- START_TRANSFER at the participant with the arm tucked, before the reach,
- TRANSFER_COMPLETE at the participant with the arm at the OTP, before the tuck.

Every key time in the robot state (what was executed) is one operator
decision. The policy's answer to it is its first "go" in that waiting
interval; the interval is extended `late_slack_s` past the operator's action
so a slightly late "go" is measured rather than called a miss. Timing error =
policy time - operator time (negative: the policy would have acted earlier).
At episode and transfer starts the policy's OTP at the operator's moment is
compared with the OTP executed (a 3x3 confusion). Proposals the operator
rejected are replayed too: a candidate that says "go" there repeats a proposal
the operator turned down.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from policy.bundle import PolicyBundle
from policy.decision_log import DecisionLog
from policy.fact_schema import ArmStatus, BaseStatus, Otp
from policy.fact_session import FactSession
from policy.labels import OTP_CLASSES, key_times
from policy.runner import PolicyRunner
from policy.vocabulary import STEP_S, TIMING_CLASSIFIER, DecisionAction, DecisionPoint

DEFAULT_TOLERANCE_S = 1.0
DEFAULT_LATE_SLACK_S = 3.0


def decision_points_of(session: FactSession) -> np.ndarray:
    """Per row, the decision point the robot is waiting at ('' when none), from the robot state.

    A decision point is the still run (base and arm STATIONARY) that ends at
    a key time: the wait at the storage desk before an episode start, at the
    participant before the reach, at the OTP before the tuck. (Derived from
    motion, not from `status`, whose labels lag the motion in FACT files.)
    """
    arm, base = session.codes("arm status"), session.codes("base status")
    still = (arm == ArmStatus.STATIONARY.code) & (base == BaseStatus.STATIONARY.code)
    # run_start[r]: first row of the still run that contains r
    breaks = np.flatnonzero(~still)
    last_break = np.full(len(session), -1)
    last_break[breaks] = breaks
    run_start = np.maximum.accumulate(last_break) + 1
    out = np.full(len(session), "", dtype=object)
    keys = key_times(session)
    for point in DecisionPoint:
        for k in keys.of(TIMING_CLASSIFIER[point]).tolist():
            if k > 0 and still[k - 1]:
                out[run_start[k - 1] : k] = point.value
    return out


@dataclass
class DecisionResult:
    session: str
    decision_point: str
    operator_time_s: float
    policy_time_s: float | None  # first "go" in the interval (None: never)
    operator_otp: str | None = None
    policy_otp: str | None = None

    @property
    def error_s(self) -> float | None:
        return None if self.policy_time_s is None else self.policy_time_s - self.operator_time_s


@dataclass
class PointSummary:
    decisions: int = 0
    agree: int = 0
    early: int = 0
    late: int = 0
    missed: int = 0
    errors_s: list[float] = field(default_factory=list)
    rejected_replayed: int = 0
    rejected_repeated: int = 0  # the candidate says "go" where the operator said "not now"

    def percent(self, count: int) -> float | None:
        return 100.0 * count / self.decisions if self.decisions else None

    def error_quantiles(self) -> dict[str, float] | None:
        if not self.errors_s:
            return None
        q = np.quantile(np.array(self.errors_s), [0.1, 0.25, 0.5, 0.75, 0.9])
        return dict(zip(("p10", "p25", "median", "p75", "p90"), (round(float(v), 3) for v in q)))


@dataclass
class ShadowReport:
    model_version: str
    sessions: list[str]
    tolerance_s: float
    points: dict[str, PointSummary]
    otp_confusion: np.ndarray  # (3, 3) rows = operator's OTP, columns = policy's
    results: list[DecisionResult]

    @property
    def otp_agreement(self) -> float | None:
        total = int(self.otp_confusion.sum())
        return float(np.trace(self.otp_confusion)) / total if total else None

    @property
    def timing_agreement(self) -> float | None:
        n = sum(p.decisions for p in self.points.values())
        return sum(p.agree for p in self.points.values()) / n if n else None

    def as_dict(self) -> dict:
        return {
            "model_version": self.model_version,
            "sessions": self.sessions,
            "tolerance_s": self.tolerance_s,
            "timing_agreement": self.timing_agreement,
            "otp_agreement": self.otp_agreement,
            "otp_confusion": {
                "classes": list(OTP_CLASSES),
                "rows_operator_columns_policy": self.otp_confusion.tolist(),
            },
            "decision_points": {
                name: {
                    "decisions": p.decisions,
                    "agree": p.agree,
                    "early": p.early,
                    "late": p.late,
                    "missed": p.missed,
                    "agree_pct": p.percent(p.agree),
                    "timing_error_s": p.error_quantiles(),
                    "rejected_replayed": p.rejected_replayed,
                    "rejected_repeated": p.rejected_repeated,
                }
                for name, p in self.points.items()
            },
        }


def _replay(runner: PolicyRunner, log: DecisionLog, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per row: did the runner decide "go", and its OTP decision ('' when not evaluated)."""
    session = log.session
    n = len(session)
    go = np.zeros(n, bool)
    otp = np.full(n, "", dtype=object)
    runner.reset()
    pose, times = session.pose, session.time
    for r in range(n):
        step = runner.push(pose[r], float(times[r]), points[r] or None)
        if step.ready:
            go[r] = step.go
            otp[r] = step.otp or ""
    return go, otp


def _extend_points(
    session: FactSession, points: np.ndarray, slack_rows: int
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    keys = key_times(session)
    key_rows = {point.value: keys.of(TIMING_CLASSIFIER[point]) for point in DecisionPoint}
    extended = points.copy()
    for point, rows in key_rows.items():
        for k in rows:
            span = slice(k, min(k + slack_rows, len(points)))
            free = extended[span] == ""
            extended[span][free] = point
    return extended, key_rows


def shadow_session(
    bundle: PolicyBundle, log: DecisionLog, late_slack_s: float = DEFAULT_LATE_SLACK_S
) -> tuple[list[DecisionResult], list[tuple[str, bool]]]:
    """Replay one log; returns a result per executed decision and (point, candidate said go) per rejection."""
    session = log.session
    slack_rows = int(round(late_slack_s / STEP_S))
    points, key_rows = _extend_points(session, decision_points_of(session), slack_rows)
    runner = PolicyRunner(bundle, robot_id=f"shadow:{log.name}")
    go, otp = _replay(runner, log, points)
    handover = session.codes("handover status")
    results: list[DecisionResult] = []
    for point, rows in key_rows.items():
        for k in rows.tolist():
            start = k - 1
            while start > 0 and points[start - 1] == point:
                start -= 1
            end = min(k + slack_rows, len(session))
            fired = np.flatnonzero(go[start:end])
            result = DecisionResult(
                session=log.name,
                decision_point=point,
                operator_time_s=float(session.time[k]),
                policy_time_s=float(session.time[start + fired[0]]) if len(fired) else None,
            )
            if point in (DecisionPoint.START_EPISODE, DecisionPoint.START_TRANSFER):
                code = int(handover[min(k + 1, len(session) - 1)])
                result.operator_otp = Otp.from_code(code).value if code >= 0 else None
                result.policy_otp = otp[k - 1] or None
            results.append(result)
    rejections = []
    for d in log.decisions:
        if d.action in (DecisionAction.REJECT, DecisionAction.VETO) and d.point is not None:
            rejections.append((d.point, bool(go[log.row_at(d.policy_time_s)])))
    return sorted(results, key=lambda r: r.operator_time_s), rejections


def shadow_evaluate(
    bundle: PolicyBundle,
    logs: Sequence[DecisionLog],
    tolerance_s: float = DEFAULT_TOLERANCE_S,
    late_slack_s: float = DEFAULT_LATE_SLACK_S,
) -> ShadowReport:
    if tolerance_s <= 0 or late_slack_s < tolerance_s:
        raise ValueError(
            f"need tolerance > 0 and late slack >= tolerance, got {tolerance_s} and {late_slack_s}"
        )
    points = {p.value: PointSummary() for p in DecisionPoint}
    confusion = np.zeros((3, 3), np.int64)
    all_results: list[DecisionResult] = []
    for log in logs:
        results, rejections = shadow_session(bundle, log, late_slack_s)
        all_results.extend(results)
        for r in results:
            summary = points[r.decision_point]
            summary.decisions += 1
            error = r.error_s
            if error is None:
                summary.missed += 1
            else:
                summary.errors_s.append(round(error, 3))
                if error < -tolerance_s:
                    summary.early += 1
                elif error > tolerance_s:
                    summary.late += 1
                else:
                    summary.agree += 1
            if r.operator_otp and r.policy_otp:
                confusion[OTP_CLASSES.index(r.operator_otp), OTP_CLASSES.index(r.policy_otp)] += 1
        for point, repeated in rejections:
            points[point].rejected_replayed += 1
            points[point].rejected_repeated += int(repeated)
    return ShadowReport(
        bundle.version, [log.name for log in logs], tolerance_s, points, confusion, all_results
    )


def shadow_markdown(report: ShadowReport) -> str:
    def pct(v: float | None) -> str:
        return "-" if v is None else f"{v:.1f}"

    lines = [
        f"Shadow evaluation of model `{report.model_version}` on {len(report.sessions)} session(s); "
        f"agreement = policy's first \"go\" within ±{report.tolerance_s:g} s of the operator's action.",
        "",
        "| decision point | decisions | agree % | early % | late % | missed % | timing error median [p10, p90] s | rejected proposals repeated |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, p in report.points.items():
        q = p.error_quantiles()
        err = "-" if q is None else f"{q['median']:+.2f} [{q['p10']:+.2f}, {q['p90']:+.2f}]"
        rej = f"{p.rejected_repeated}/{p.rejected_replayed}" if p.rejected_replayed else "-"
        lines.append(
            f"| {name} | {p.decisions} | {pct(p.percent(p.agree))} | {pct(p.percent(p.early))} | "
            f"{pct(p.percent(p.late))} | {pct(p.percent(p.missed))} | {err} | {rej} |"
        )
    agreement = report.otp_agreement
    lines += [
        "",
        f"OTP agreement: {pct(None if agreement is None else 100 * agreement)} % (rows: operator, columns: policy)",
        "",
    ]
    lines += ["| operator \\ policy | " + " | ".join(OTP_CLASSES) + " |", "|---|---|---|---|"]
    for i, name in enumerate(OTP_CLASSES):
        lines.append(f"| {name} | " + " | ".join(str(int(v)) for v in report.otp_confusion[i]) + " |")
    return "\n".join(lines) + "\n"
