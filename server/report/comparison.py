"""Conditions compared as the paper did: Bayesian A/B tests on counts, one-way ANOVA on durations,
Wilcoxon signed-rank on questionnaire scale scores (statistics in `stats.py`)."""

from __future__ import annotations

from collections.abc import Sequence
from itertools import combinations

import numpy as np

from policy.vocabulary import DecisionAction
from server.instruments import InstrumentError, instruments
from server.report.record import SessionRecord
from server.report.stats import one_way_anova, poisson_ab, wilcoxon_paired
from server.report.tables import Table, groups_of

# What counts as the operator stepping in: turning a proposal down, correcting it, or commanding by hand.
INTERVENTIONS = (DecisionAction.REJECT, DecisionAction.VETO, DecisionAction.CHANGE_OTP, DecisionAction.MANUAL)


def _count_metrics(sessions: Sequence[SessionRecord]) -> dict[str, tuple[int, float]]:
    """name -> (count, exposure). Episodes and interventions per hour; BAD episodes per labelled episode."""
    hours = sum(s.duration_s for s in sessions) / 3600.0
    episodes = [e for s in sessions for e in s.episodes]
    labelled = [e for e in episodes if e.quality is not None]
    interventions = sum(d.action in INTERVENTIONS for s in sessions for d in s.decisions)
    return {
        "episodes per hour": (len(episodes), hours),
        "BAD episodes per labelled episode": (
            sum(e.quality == "BAD" for e in labelled),
            float(len(labelled)),
        ),
        "operator interventions per hour": (interventions, hours),
    }


def poisson_table(sessions: Sequence[SessionRecord], seed: int = 0) -> Table:
    by_condition = groups_of(sessions, "condition")
    rows = []
    for a, b in combinations(sorted(by_condition), 2):
        ma, mb = _count_metrics(by_condition[a]), _count_metrics(by_condition[b])
        for metric in ma:
            (ka, ta), (kb, tb) = ma[metric], mb[metric]
            if ta <= 0 or tb <= 0:
                continue
            r = poisson_ab(ka, ta, kb, tb, seed=seed)
            rows.append(
                {
                    "metric": metric,
                    "a": a,
                    "b": b,
                    "count_a": ka,
                    "exposure_a": ta,
                    "count_b": kb,
                    "exposure_b": tb,
                    "rate_a": ka / ta,
                    "rate_b": kb / tb,
                    "p_a_greater": r.p_a_greater,
                    "ratio_ci_low": r.ratio_ci[0],
                    "ratio_ci_high": r.ratio_ci[1],
                    "difference_ci_low": r.difference_ci[0],
                    "difference_ci_high": r.difference_ci[1],
                }
            )
    columns = [
        "metric",
        "a",
        "b",
        "count_a",
        "exposure_a",
        "count_b",
        "exposure_b",
        "rate_a",
        "rate_b",
        "p_a_greater",
        "ratio_ci_low",
        "ratio_ci_high",
        "difference_ci_low",
        "difference_ci_high",
    ]
    return Table(
        "bayes_counts",
        "Bayesian A/B on counts (Poisson, Gamma prior): P(rate A > rate B), 90 % "
        "credible intervals of A/B and A-B",
        columns,
        rows,
    )


DURATIONS = ("length_s", "pause_work_s", "pause_storage_s")


def anova_table(sessions: Sequence[SessionRecord]) -> Table:
    by_condition = groups_of(sessions, "condition")
    rows = []
    for name in DURATIONS:
        groups = [
            [getattr(e, name) for s in by_condition[c] for e in s.episodes if getattr(e, name) is not None]
            for c in sorted(by_condition)
        ]
        result = one_way_anova(groups)
        rows.append(
            {
                "measure": f"episode {name}",
                "conditions": " / ".join(sorted(by_condition)),
                "means": " / ".join("-" if not g else f"{np.mean(g):.2f}" for g in groups),
                "f": result.f if result else None,
                "df": f"{result.df_between}, {result.df_within}" if result else "",
                "p": result.p if result else None,
                "eta_squared": result.eta_squared if result else None,
            }
        )
    return Table(
        "anova_durations",
        "One-way ANOVA across conditions on episode and pause durations (eta squared)",
        ["measure", "conditions", "means", "f", "df", "p", "eta_squared"],
        rows,
    )


def scale_scores(session: SessionRecord) -> dict[tuple[str, str, str], float]:
    """(stage, instrument, scale) -> score, for every fully answered scale (the newest answer per item)."""
    answers: dict[tuple[str, str, str], dict[str, float]] = {}
    for a in session.answers:
        answers.setdefault((a.stage, a.instrument, a.scale), {})[a.item] = a.value
    out = {}
    known = instruments()
    for key, values in answers.items():
        try:
            score = known[key[1]].scale(key[2]).score(values) if key[1] in known else None
        except InstrumentError:
            score = None
        if score is not None:
            out[key] = score
    return out


def participant_scores(sessions: Sequence[SessionRecord]) -> dict[tuple[str, str, str, str], float]:
    """(participant, condition, instrument, scale) -> mean score over that participant's stages."""
    pooled: dict[tuple[str, str, str, str], list[float]] = {}
    for s in sessions:
        for (_, instrument, scale), score in scale_scores(s).items():
            pooled.setdefault((s.participant, s.condition, instrument, scale), []).append(score)
    return {k: float(np.mean(v)) for k, v in pooled.items()}


def scores_table(sessions: Sequence[SessionRecord]) -> Table:
    rows = [
        {
            "session": s.id,
            "participant": s.participant,
            "condition": s.condition,
            "stage": stage,
            "instrument": inst,
            "scale": scale,
            "score": score,
        }
        for s in sessions
        for (stage, inst, scale), score in sorted(scale_scores(s).items())
    ]
    return Table(
        "scale_scores",
        "Questionnaire scale scores (reverse items mirrored)",
        ["session", "participant", "condition", "stage", "instrument", "scale", "score"],
        rows,
    )


def wilcoxon_table(sessions: Sequence[SessionRecord]) -> Table:
    scores = participant_scores(sessions)
    conditions = sorted({k[1] for k in scores})
    scales = sorted({(k[2], k[3]) for k in scores})
    rows = []
    for a, b in combinations(conditions, 2):
        for instrument, scale in scales:
            people = sorted(
                {
                    k[0]
                    for k in scores
                    if (k[0], a, instrument, scale) in scores and (k[0], b, instrument, scale) in scores
                }
            )
            xa = [scores[(p, a, instrument, scale)] for p in people]
            xb = [scores[(p, b, instrument, scale)] for p in people]
            result = wilcoxon_paired(xa, xb)
            rows.append(
                {
                    "instrument": instrument,
                    "scale": scale,
                    "a": a,
                    "b": b,
                    "pairs": len(people),
                    "median_a": float(np.median(xa)) if xa else None,
                    "median_b": float(np.median(xb)) if xb else None,
                    "w": result.statistic if result else None,
                    "p": result.p if result else None,
                }
            )
    return Table(
        "wilcoxon_scales",
        "Wilcoxon signed-rank on scale scores, paired by participant",
        ["instrument", "scale", "a", "b", "pairs", "median_a", "median_b", "w", "p"],
        rows,
    )


def comparison_tables(sessions: Sequence[SessionRecord], seed: int = 0) -> list[Table]:
    return [
        poisson_table(sessions, seed),
        anova_table(sessions),
        scores_table(sessions),
        wilcoxon_table(sessions),
    ]
