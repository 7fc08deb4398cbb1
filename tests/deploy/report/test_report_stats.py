"""The report's statistics: bootstrap CIs over seeds, the headline sentence, IQM and P(A > B)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from scipy import stats

from scenaug.common.seeding import derive_rng
from scenaug.deploy.report.stats import compare, iqm, mean_ci, probability_of_improvement, welch_interval


def _draw(i: int, effect: float) -> tuple[np.ndarray, np.ndarray]:
    rng = derive_rng(11, "test-report-stats", i)
    sr = 0.2 + rng.normal(0.0, 0.05, 5)
    return 0.2 + effect + rng.normal(0.0, 0.05, 5), sr


def test_a_known_effect_gives_a_sentence_saying_the_ci_excludes_zero() -> None:
    saug, sr = _draw(0, 0.3)
    c = compare(saug, sr, "sac_saug", "sac_sr")
    assert c.diff == saug.mean() - sr.mean()
    assert 0 < c.low < c.diff < c.high
    assert c.sentence.startswith("sac_saug − sac_sr on unseen suites: +0.")
    assert c.sentence.endswith("over 5 seeds each: sac_saug is ahead (CI excludes 0)")


def test_the_interval_covers_the_true_effect_in_most_draws() -> None:
    # Nominal 95%; with 5 seeds a bootstrap interval is narrower than that (about 87% in
    # 100 draws here): a wrong centre or a per-episode (too narrow) interval falls far below.
    draws = [_draw(i, 0.3) for i in range(40)]
    covered = [c.low <= 0.3 <= c.high for c in (compare(a, b, "a", "b", seed=i) for i, (a, b) in enumerate(draws))]
    assert np.mean(covered) >= 0.75


def test_no_effect_says_no_detectable_difference() -> None:
    rng = derive_rng(3, "test-report-stats-null")
    a, b = rng.normal(0.2, 0.05, 5), rng.normal(0.2, 0.05, 5)
    c = compare(a, b, "sac_saug", "sac_sr")
    assert c.low < 0 < c.high
    assert c.sentence.endswith("no detectable difference (CI includes 0)")


def test_a_method_behind_is_named_as_the_one_ahead_is_not() -> None:
    sr, saug = _draw(1, 0.3)  # swapped: saug is the lower one
    c = compare(saug, sr, "sac_saug", "sac_sr")
    assert c.high < 0 and c.sentence.endswith("sac_sr is ahead (CI excludes 0)")


def test_fewer_than_two_seeds_gives_no_ci() -> None:
    c = compare(np.array([0.5]), np.array([0.1, 0.2, 0.3]), "sac_saug", "sac_sr")
    assert np.isnan(c.low) and not c.excludes_zero
    assert c.sentence == (
        "sac_saug − sac_sr on unseen suites: +0.300 over 1 and 3 seeds: no CI can be given with fewer than 2 seeds per method"
    )


def test_iqm_and_probability_of_improvement_by_hand() -> None:
    assert iqm(np.array([0.0, 1.0, 2.0, 3.0, 100.0])) == 2.0  # one seed trimmed at each end
    # pairs (1,0) win, (1,2) lose, (2,0) win, (2,2) tie: (1 + 0 + 1 + 0.5) / 4
    assert probability_of_improvement(np.array([1.0, 2.0]), np.array([0.0, 2.0])) == 0.625


def test_mean_ci_is_per_column_and_collapses_on_constant_seeds() -> None:
    rng = derive_rng(5, "test-mean-ci")
    x = np.stack([rng.normal(0.0, 0.1, 5), rng.normal(0.5, 0.1, 5), np.full(5, 0.7)], axis=1)
    low, high = mean_ci(x)
    assert low.shape == high.shape == (3,)
    means = x.mean(axis=0)
    assert np.all(low <= means) and np.all(means <= high)
    assert high[0] < low[1]  # two columns 0.5 apart, seed noise 0.1: apart
    assert low[2] == high[2] == 0.7  # every seed equal: BCa is undefined, the percentile interval is the point
    assert np.isnan(mean_ci(x[:1])[0]).all()


@pytest.mark.slow
def test_welch_cross_check_is_wider_than_the_bootstrap_and_covers_as_nominal() -> None:
    # Welch's t interval assumes near-normal per-seed values (true here) and keeps ~95%
    # coverage at 5 seeds, where the bootstrap runs narrow: over 40 draws it covers more often.
    draws = [_draw(i, 0.3) for i in range(40)]
    comps = [compare(a, b, "a", "b", seed=i) for i, (a, b) in enumerate(draws)]
    assert all(c.welch_low < c.diff < c.welch_high for c in comps)
    assert np.mean([c.welch_high - c.welch_low > c.high - c.low for c in comps]) > 0.9
    welch = np.mean([c.welch_low <= 0.3 <= c.welch_high for c in comps])
    assert welch >= 0.9 and welch >= np.mean([c.low <= 0.3 <= c.high for c in comps])


@pytest.mark.parametrize(
    ("a", "b"),
    [([0.3, 0.3], [0.2, 0.1]), ([-1.0, -1.0, -1.0], [0.5, 0.52, 0.49]), ([0.2, 0.2], [0.2, 0.2]), ([0.3], [0.1])],
)
def test_degenerate_seeds_give_no_runtime_warning(a: list[float], b: list[float]) -> None:
    # Issue 23: every seed of one method equal (e.g. all failed, S = -1) made scipy's ttest_ind
    # warn "catastrophic cancellation" (a raw RuntimeWarning in `scenaug report`'s output).
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        c = compare(np.array(a), np.array(b), "sac_saug", "sac_sr")
    assert np.isfinite(c.diff)
    if len(a) < 2:
        assert "no CI can be given with fewer than 2 seeds per method" in c.sentence and "1 seed each" in c.sentence


def test_welch_interval_is_scipys_where_scipy_gives_one() -> None:
    rng = derive_rng(7, "test-welch")
    for n_a, n_b in ((5, 5), (3, 7), (2, 2)):
        a, b = rng.normal(0.3, 0.1, n_a), rng.normal(0.1, 0.2, n_b)
        ref = stats.ttest_ind(a, b, equal_var=False).confidence_interval(0.95)
        assert welch_interval(a, b) == pytest.approx((ref.low, ref.high), rel=1e-9)
    one_constant = welch_interval(np.array([0.3, 0.3]), np.array([0.2, 0.1]))  # the spread is all b's
    assert one_constant == pytest.approx((0.15 - 12.7062 * 0.05, 0.15 + 12.7062 * 0.05), rel=1e-4)
    assert np.isnan(welch_interval(np.array([0.2, 0.2]), np.array([0.1, 0.1]))).all()


def test_no_spread_over_seeds_is_said_and_never_called_ahead() -> None:
    c = compare(np.array([0.3, 0.3]), np.array([0.1, 0.1]), "sac_saug", "sac_sr")
    assert c.degenerate and not c.excludes_zero
    assert c.sentence.endswith("no spread over seeds (every seed of each method scored the same), so the interval is a point, not evidence")
