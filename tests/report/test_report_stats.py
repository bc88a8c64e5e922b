"""The comparison statistics against what the maths gives on small hand-made inputs."""

import math

import numpy as np
import pytest
from scipy import integrate, stats

from server.instruments import instruments
from server.report.stats import DRAWS, one_way_anova, poisson_ab, wilcoxon_paired


def test_poisson_ab_conjugate_posterior_and_probability():
    r = poisson_ab(12, 2.0, 5, 1.5, prior_shape=1.0, prior_rate=0.5, seed=3)
    assert (r.shape_a, r.rate_a, r.shape_b, r.rate_b) == (13.0, 2.5, 6.0, 2.0)  # Gamma(a + k, b + t), exactly
    # P(A > B) = integral of f_B(x) * (1 - F_A(x)); the Monte Carlo estimate is within 5 standard errors
    exact, _ = integrate.quad(
        lambda x: stats.gamma.pdf(x, 6, scale=1 / 2.0) * stats.gamma.sf(x, 13, scale=1 / 2.5), 0, np.inf
    )
    assert abs(r.p_a_greater - exact) < 5 * math.sqrt(exact * (1 - exact) / DRAWS)
    # (A / B) * (shape_b / rate_b) / (shape_a / rate_a) ~ F(2 shape_a, 2 shape_b)
    scale = (13 / 2.5) / (6 / 2.0)
    for got, q in zip(r.ratio_ci, (0.05, 0.95)):
        assert got == pytest.approx(stats.f.ppf(q, 26, 12) * scale, rel=0.02)  # quantile MC error ~0.5 %
    assert r.difference_ci[0] < 13 / 2.5 - 6 / 2.0 < r.difference_ci[1]
    assert poisson_ab(12, 2.0, 5, 1.5, seed=3) == poisson_ab(12, 2.0, 5, 1.5, seed=3)  # seeded


def test_poisson_ab_refuses_bad_input():
    with pytest.raises(ValueError, match="exposures > 0"):
        poisson_ab(1, 0.0, 1, 1.0)


def test_anova_textbook_example():
    groups = [[6, 8, 4, 5, 3, 4], [8, 12, 9, 11, 6, 8], [13, 9, 11, 8, 7, 12]]
    a = one_way_anova(groups)  # SS between 84, SS within 68, df 2 and 15
    assert (a.df_between, a.df_within, a.n) == (2, 15, 18)
    assert a.f == pytest.approx(42 / (68 / 15), rel=1e-12)
    assert a.eta_squared == pytest.approx(84 / 152, rel=1e-12)
    assert a.p == pytest.approx(stats.f.sf(42 / (68 / 15), 2, 15), rel=1e-9)
    assert one_way_anova([[1, 2, 3]]) is None and one_way_anova([[1, 1], [2, 2]]) is None  # undefined


def test_wilcoxon_exact_small_samples():
    w = wilcoxon_paired([1, 2, 3, 4, 5], [0, 0, 0, 0, 0])
    assert (w.statistic, w.pairs) == (0.0, 5)
    assert w.p == pytest.approx(2 / 32)  # the only sign pattern as extreme, both tails, of 2^5
    w = wilcoxon_paired([1, -2, 3, 4, 5, 6], [0] * 6)
    assert w.statistic == 2.0  # W- = rank 2
    assert w.p == pytest.approx(2 * 3 / 64)  # subsets of ranks 1..6 summing to <= 2: {}, {1}, {2}
    assert wilcoxon_paired([1, 2], [1, 2]) is None
    with pytest.raises(ValueError, match="equal lengths"):
        wilcoxon_paired([1], [1, 2])


def test_scale_score_mirrors_reverse_items():
    safety = instruments()["perception"].scale("safety")  # 5 points, sa3 reversed
    assert safety.score({"sa1": 4, "sa2": 2, "sa3": 1}) == pytest.approx((4 + 2 + 5) / 3)
    assert safety.score({"sa1": 4}) is None
    assert {i.when for i in instruments().values()} == {"before", "stage", "end"}
