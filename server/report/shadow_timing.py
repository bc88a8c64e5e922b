"""The policy's timing against the operator by replay: `policy.shadow` run over the report's sessions with a
model (`report --model`), as a table and a histogram beside the record's own timing table."""

from __future__ import annotations

from collections.abc import Sequence

from server.report.tables import Table
from server.store import Store


def shadow_report(store: Store, session_ids: Sequence[int], bundle):
    """`policy.shadow.shadow_evaluate` over the sessions that have FACT frames (None if none has)."""
    from policy.shadow import shadow_evaluate
    from server.training_data import decision_logs

    with_frames = {r[0] for r in store.db.execute("SELECT DISTINCT session_id FROM frames")}
    chosen = [str(i) for i in session_ids if i in with_frames]
    if not chosen:
        return None
    return shadow_evaluate(bundle, decision_logs(store, chosen), late_slack_s=3.0)


def shadow_table(report) -> Table:
    columns = [
        "decision_point",
        "decisions",
        "agree_pct",
        "early",
        "late",
        "missed",
        "p10_error_s",
        "median_error_s",
        "p90_error_s",
    ]
    rows = []
    if report is not None:
        for point, p in report.points.items():
            q = p.error_quantiles() or {}
            rows.append(
                {
                    "decision_point": point,
                    "decisions": p.decisions,
                    "agree_pct": p.percent(p.agree),
                    "early": p.early,
                    "late": p.late,
                    "missed": p.missed,
                    "p10_error_s": q.get("p10"),
                    "median_error_s": q.get("median"),
                    "p90_error_s": q.get("p90"),
                }
            )
    title = "Replayed policy timing against the operator (policy.shadow" + (
        f", model {report.model_version}, tolerance {report.tolerance_s:g} s)" if report else ")"
    )
    return Table("shadow_timing", title, columns, rows)


def shadow_png(report) -> bytes:
    from server.report.plots import _figure, _png

    figure, ax = _figure()
    points = report.points if report is not None else {}
    for point, p in points.items():
        if p.errors_s:
            ax.hist(p.errors_s, bins=20, alpha=0.6, label=point)
    ax.axvline(0.0, color="black", linewidth=1)
    ax.set(
        title="Replayed policy minus operator (shadow)",
        xlabel="s (negative: the policy was earlier)",
        ylabel="decisions",
    )
    if any(p.errors_s for p in points.values()):
        ax.legend(fontsize=8)
    return _png(figure)
