"""The statistics of `scenaug report`: bootstrap CIs over seeds and the headline.

Seeds are the unit of replication: a run's episodes share its policy, so they
are not independent, and every interval here resamples seeds, never episodes.
For method m with seeds i = 1..n_m and a per-seed number x_{m,i} (a late
average, a success rate, ...):

    mean_m     = (1 / n_m) sum_i x_{m,i}
    CI_m       = the 95% bootstrap interval of mean_m over resampled seeds
    diff(A, B) = mean_A - mean_B, with the two-sample bootstrap interval:
                 A's and B's seeds are resampled apart (independent runs)
    IQM_m      = the mean of the x_{m,i} between the 25th and 75th percentiles
                 (scipy.stats.trim_mean(x, 0.25), as rliable defines it)
    P(A > B)   = (1 / (n_A n_B)) sum_{i,j} [x_{A,i} > x_{B,j}] + 0.5 [x_{A,i} = x_{B,j}]
                 (the Mann-Whitney U of A over B, normalised: rliable's
                 probability of improvement on one task)

Intervals come from :func:`scipy.stats.bootstrap` (BCa; the percentile
interval where BCa is undefined, e.g. every seed equal). With 5 seeds per
method the two-sample interval covered a known effect in about 87% of 100
simulated draws, not 95%: a bootstrap over so few seeds is optimistic, so a
CI that only just excludes 0 is weak evidence; the headline also gives Welch's t
interval of the difference, which is wider at small n. Each call takes a
seed, so a report is the same every time it is made from the same table::

    lo, hi = mean_ci(per_seed, seed=0)                  # per_seed (n,) or (n, G): CI per column
    h = compare(late["sac_saug"], late["sac_sr"], "sac_saug", "sac_sr", seed=0)
    print(h.sentence)   # sac_saug − sac_sr on unseen suites: +0.12 [95% CI +0.03, +0.21] over 5 seeds each: ...

rliable itself is not a dependency: it pulls pandas, statsmodels, arch and
seaborn for two statistics that scipy gives here in a few lines.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from typing import NamedTuple

import numpy as np
from scipy import stats

from scenaug.common.seeding import derive_seed

CONFIDENCE = 0.95
N_RESAMPLES = 9999
"""scipy's default; the curves' bands use fewer (:data:`BAND_RESAMPLES`)."""
BAND_RESAMPLES = 1000


def _bootstrap(
    data: tuple[np.ndarray, ...],
    statistic: Callable[..., np.ndarray],
    seed: int,
    n_resamples: int,
) -> tuple[np.ndarray, np.ndarray]:
    """scipy's BCa interval along axis 0, the percentile interval where BCa gives NaN."""
    rng = np.random.default_rng(derive_seed(seed, "report-bootstrap"))
    lows = highs = np.empty(0)
    for method in ("BCa", "percentile"):
        with warnings.catch_warnings():  # BCa on constant data warns and returns NaN: fall through
            warnings.simplefilter("ignore")
            res = stats.bootstrap(
                data, statistic, n_resamples=n_resamples, confidence_level=CONFIDENCE,
                method=method, vectorized=True, axis=0, rng=rng,
            )  # fmt: skip
        low, high = np.asarray(res.confidence_interval.low), np.asarray(res.confidence_interval.high)
        if method == "BCa":
            lows, highs = low.astype(float), high.astype(float)
            bad = ~(np.isfinite(lows) & np.isfinite(highs))
            if not bad.any():
                break
        else:
            lows, highs = np.where(bad, low, lows), np.where(bad, high, highs)
    return lows, highs


def _mean(x: np.ndarray, axis: int = 0) -> np.ndarray:
    return np.asarray(np.mean(x, axis=axis))


def _diff(x: np.ndarray, y: np.ndarray, axis: int = 0) -> np.ndarray:
    return np.asarray(np.mean(x, axis=axis) - np.mean(y, axis=axis))


def mean_ci(
    per_seed: np.ndarray, seed: int = 0, n_resamples: int = N_RESAMPLES
) -> tuple[np.ndarray, np.ndarray]:
    """The 95% bootstrap interval (low, high) of the mean over seeds (axis 0) of ``per_seed``,
    shape (n,) or (n, G) (one interval per column); NaN with fewer than 2 seeds."""
    x = np.asarray(per_seed, dtype=np.float64)
    shape = x.shape[1:]
    if x.shape[0] < 2:
        return np.full(shape, np.nan), np.full(shape, np.nan)
    low, high = _bootstrap((x,), _mean, seed, n_resamples)
    return low.reshape(shape), high.reshape(shape)


def iqm(per_seed: np.ndarray) -> float:
    """The interquartile mean (the mean of the middle 50%), robust to one outlying seed."""
    return float(stats.trim_mean(np.asarray(per_seed, dtype=np.float64), 0.25))


def probability_of_improvement(a: np.ndarray, b: np.ndarray) -> float:
    """P(X_A > X_B) for a seed of A and a seed of B drawn at random, ties counted half."""
    u = stats.mannwhitneyu(np.asarray(a, float), np.asarray(b, float), alternative="two-sided").statistic
    return float(u) / (len(a) * len(b))


class Comparison(NamedTuple):
    """A − B over seeds: the difference of means, its interval, and the sentence that says it."""

    a: str
    b: str
    n_a: int
    n_b: int
    diff: float
    low: float
    """NaN when either method has fewer than 2 seeds."""
    high: float
    iqm_a: float
    iqm_b: float
    p_improvement: float
    sentence: str
    welch_low: float = float("nan")
    """Welch's t interval of the same difference: a cross-check that does not share the
    bootstrap's optimism at 5 seeds (its coverage assumes roughly normal per-seed values)."""
    welch_high: float = float("nan")

    @property
    def degenerate(self) -> bool:
        """Every seed of each method has the same value: the bootstrap interval is the point diff."""
        return bool(np.isfinite(self.low) and self.low == self.high)

    @property
    def excludes_zero(self) -> bool:
        return bool(np.isfinite(self.low) and not self.degenerate and (self.low > 0 or self.high < 0))


def compare(
    a: np.ndarray, b: np.ndarray, name_a: str, name_b: str, what: str = "unseen suites", seed: int = 0
) -> Comparison:
    """Method ``name_a`` (per-seed values ``a``) against ``name_b`` (``b``), with the headline sentence."""
    xa, xb = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if xa.size == 0 or xb.size == 0:
        missing = name_a if xa.size == 0 else name_b
        raise ValueError(f"compare: method {missing} has no seeds with results on {what}")
    diff = float(xa.mean() - xb.mean())
    low = high = float("nan")
    if xa.size >= 2 and xb.size >= 2:
        lo, hi = _bootstrap((xa, xb), _diff, seed, N_RESAMPLES)
        low, high = float(lo), float(hi)
    c = Comparison(name_a, name_b, xa.size, xb.size, diff, low, high, iqm(xa), iqm(xb),
                   probability_of_improvement(xa, xb), "", *welch_interval(xa, xb))  # fmt: skip
    return c._replace(sentence=_sentence(c, what))


def welch_interval(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """Welch's t interval of mean(a) − mean(b), written out: (NaN, NaN) with fewer than 2 seeds
    on a side or no spread on either (every seed of each method equal: nothing to estimate).

    With s² the sample variances and n the seed counts, the half-width is
    t_{0.975, ν} · sqrt(s_a²/n_a + s_b²/n_b), ν the Welch-Satterthwaite degrees of freedom
    (s_a²/n_a + s_b²/n_b)² / ((s_a²/n_a)²/(n_a − 1) + (s_b²/n_b)²/(n_b − 1)). Written here
    rather than scipy's ttest_ind, which warns (a raw RuntimeWarning, "catastrophic
    cancellation") when one method's seeds are all equal, e.g. all failed (S = −1)."""
    if a.size < 2 or b.size < 2:
        return float("nan"), float("nan")
    va, vb = float(np.var(a, ddof=1)) / a.size, float(np.var(b, ddof=1)) / b.size
    if va + vb <= 0.0:
        return float("nan"), float("nan")
    dof = (va + vb) ** 2 / (va**2 / (a.size - 1) + vb**2 / (b.size - 1))
    half = float(stats.t.ppf(0.5 + CONFIDENCE / 2, dof)) * (va + vb) ** 0.5
    diff = float(a.mean() - b.mean())
    return diff - half, diff + half


def _count(n: int) -> str:
    return f"{n} seed{'s' if n != 1 else ''}"


def _seeds(c: Comparison) -> str:
    return f"{_count(c.n_a)} each" if c.n_a == c.n_b else f"{c.n_a} and {_count(c.n_b)}"


def _sentence(c: Comparison, what: str) -> str:
    head = f"{c.a} − {c.b} on {what}: {c.diff:+.3f}"
    if not np.isfinite(c.low):
        return f"{head} over {_seeds(c)}: no CI can be given with fewer than 2 seeds per method"
    ci = f"{head} [95% CI {c.low:+.3f}, {c.high:+.3f}] over {_seeds(c)}"
    if c.degenerate:
        return f"{ci}: no spread over seeds (every seed of each method scored the same), so the interval is a point, not evidence"
    if not c.excludes_zero:
        return f"{ci}: no detectable difference (CI includes 0)"
    ahead = c.a if c.diff > 0 else c.b
    return f"{ci}: {ahead} is ahead (CI excludes 0)"
