"""The report's figures as PNG bytes, drawn with matplotlib's Agg backend (no display, no CDN)."""

from __future__ import annotations

import io
from collections.abc import Sequence

import numpy as np

from server.report.record import SessionRecord
from server.report.tables import FIFTHS, groups_of, otp_by_fifth, timing_errors

PLOTS = ("timing_errors", "otp_by_fifth", "episode_length")


def _figure(width: float = 7.0, height: float = 3.6):
    import matplotlib

    matplotlib.use("Agg", force=True)
    from matplotlib.figure import Figure  # a Figure without pyplot: no global state, thread-safe

    figure = Figure(figsize=(width, height), dpi=100, layout="constrained")
    return figure, figure.add_subplot()


def _png(figure) -> bytes:
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png")
    return buffer.getvalue()


def timing_errors_png(sessions: Sequence[SessionRecord]) -> bytes:
    figure, ax = _figure()
    errors = [t for s in sessions for t in timing_errors(s) if t.error_s is not None]
    for primitive in sorted({t.primitive for t in errors}):
        ax.hist([t.error_s for t in errors if t.primitive == primitive], bins=20, alpha=0.6, label=primitive)
    ax.axvline(0.0, color="black", linewidth=1)
    ax.set(
        title="Policy minus operator start time",
        xlabel="s (negative: the policy was earlier)",
        ylabel="operator starts",
    )
    if errors:
        ax.legend(fontsize=8)
    else:
        ax.text(0.5, 0.5, "no operator starts with a proposal", ha="center", transform=ax.transAxes)
    return _png(figure)


def otp_by_fifth_png(sessions: Sequence[SessionRecord]) -> bytes:
    figure, ax = _figure()
    x = np.arange(1, FIFTHS + 1)
    for condition, group in groups_of(sessions, "condition").items():
        kept, decided = otp_by_fifth(group)
        y = [100.0 * k / d if d else np.nan for k, d in zip(kept, decided)]
        ax.plot(x, y, marker="o", label=condition)
    ax.set(
        title="OTP accuracy by fifth of episodes",
        xlabel="fifth of the session's episodes",
        ylabel="operator kept the policy's OTP, %",
        ylim=(0, 105),
        xticks=x,
    )
    ax.legend(fontsize=8)
    return _png(figure)


def episode_length_png(sessions: Sequence[SessionRecord]) -> bytes:
    figure, ax = _figure()
    groups = groups_of(sessions, "condition")
    names = sorted(groups)
    data = [[e.length_s for s in groups[c] for e in s.episodes if e.length_s is not None] for c in names]
    ax.boxplot([d if d else [np.nan] for d in data], tick_labels=names)
    ax.set(title="Episode length by condition", ylabel="s")
    return _png(figure)


def plot_png(name: str, sessions: Sequence[SessionRecord]) -> bytes:
    if name not in PLOTS:
        raise KeyError(name)
    return {
        "timing_errors": timing_errors_png,
        "otp_by_fifth": otp_by_fifth_png,
        "episode_length": episode_length_png,
    }[name](sessions)
