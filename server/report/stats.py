"""The condition comparison's statistics, with scipy.stats and seeded numpy sampling (docs/REPORT.md).

- `poisson_ab`: counts k over exposure t (hours, episodes) in two conditions, Poisson likelihood, Gamma(a, b)
  prior (shape a, rate b). The posterior is conjugate: Gamma(a + k, b + t). P(rate A > rate B) and the
  90 % equal-tailed credible intervals of the ratio and difference come from posterior draws (seeded).
- `one_way_anova`: scipy.stats.f_oneway, with eta squared = SS between / SS total.
- `wilcoxon_paired`: scipy.stats.wilcoxon on paired scores (e.g. one participant's scale score in two
  conditions).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np

PRIOR_SHAPE, PRIOR_RATE = 1.0, 1e-3  # weak: mean 1000 per unit exposure, so the data decide
DRAWS = 200_000
CREDIBLE = 0.90


@dataclass(frozen=True)
class PoissonAB:
    count_a: int
    exposure_a: float
    count_b: int
    exposure_b: float
    shape_a: float  # posterior Gamma(shape, rate) of each rate
    rate_a: float
    shape_b: float
    rate_b: float
    p_a_greater: float  # P(rate A > rate B | data)
    ratio_ci: tuple[float, float]  # 90 % credible interval of rate A / rate B
    difference_ci: tuple[float, float]  # of rate A - rate B
    draws: int

    def as_dict(self) -> dict:
        return asdict(self)


def poisson_ab(
    count_a: int,
    exposure_a: float,
    count_b: int,
    exposure_b: float,
    prior_shape: float = PRIOR_SHAPE,
    prior_rate: float = PRIOR_RATE,
    draws: int = DRAWS,
    seed: int = 0,
) -> PoissonAB:
    if min(count_a, count_b) < 0 or min(exposure_a, exposure_b) <= 0:
        raise ValueError(
            f"counts must be >= 0 and exposures > 0, got {count_a}/{exposure_a}, {count_b}/{exposure_b}"
        )
    shape_a, rate_a = prior_shape + count_a, prior_rate + exposure_a
    shape_b, rate_b = prior_shape + count_b, prior_rate + exposure_b
    rng = np.random.default_rng(seed)
    a = rng.gamma(shape_a, 1.0 / rate_a, draws)
    b = rng.gamma(shape_b, 1.0 / rate_b, draws)
    tails = [(1 - CREDIBLE) / 2, 1 - (1 - CREDIBLE) / 2]
    ratio, diff = np.quantile(a / b, tails), np.quantile(a - b, tails)
    return PoissonAB(
        count_a,
        float(exposure_a),
        count_b,
        float(exposure_b),
        shape_a,
        rate_a,
        shape_b,
        rate_b,
        float(np.mean(a > b)),
        (float(ratio[0]), float(ratio[1])),
        (float(diff[0]), float(diff[1])),
        draws,
    )


@dataclass(frozen=True)
class Anova:
    f: float
    p: float
    df_between: int
    df_within: int
    eta_squared: float
    groups: int
    n: int


def one_way_anova(groups: Sequence[Sequence[float]]) -> Anova | None:
    """None when it cannot be computed: fewer than two groups, or no within-group spread to compare."""
    from scipy import stats

    groups = [np.asarray(g, dtype=float) for g in groups if len(g)]
    n = sum(len(g) for g in groups)
    if len(groups) < 2 or n <= len(groups):
        return None
    everything = np.concatenate(groups)
    ss_total = float(np.sum((everything - everything.mean()) ** 2))
    ss_between = float(sum(len(g) * (g.mean() - everything.mean()) ** 2 for g in groups))
    if ss_total == 0 or ss_total - ss_between <= 1e-12 * ss_total:
        return None
    result = stats.f_oneway(*groups)
    return Anova(
        float(result.statistic),
        float(result.pvalue),
        len(groups) - 1,
        n - len(groups),
        ss_between / ss_total,
        len(groups),
        n,
    )


@dataclass(frozen=True)
class Wilcoxon:
    statistic: float  # min(W+, W-) for the two-sided test
    p: float
    pairs: int
    median_difference: float


def wilcoxon_paired(a: Sequence[float], b: Sequence[float]) -> Wilcoxon | None:
    """None with no pair or no nonzero difference (the test is undefined)."""
    from scipy import stats

    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if len(a) != len(b):
        raise ValueError(f"paired scores need equal lengths, got {len(a)} and {len(b)}")
    if not len(a) or not np.any(a - b):
        return None
    result = stats.wilcoxon(a, b)
    return Wilcoxon(float(result.statistic), float(result.pvalue), len(a), float(np.median(a - b)))
