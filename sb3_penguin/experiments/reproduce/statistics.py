"""The statistics of a results folder: interval estimates with rliable, tests with SciPy.

Two kinds of numbers, used for two purposes:

- **Descriptive, with rliable** (Agarwal et al. 2021, "Deep RL at the edge of the statistical
  precipice"): the interquartile mean (IQM, :func:`rliable.metrics.aggregate_iqm`) with a 95%
  stratified-bootstrap confidence interval (:func:`rliable.library.get_interval_estimates`) of
  the final return and of the AUC, per cell and aggregated over the conditions of a suite (on
  returns normalised per condition, :func:`normalisers`); performance profiles (the score
  distribution of :func:`rliable.library.create_performance_profile`); and the probability of
  improvement of one model over another (:func:`rliable.metrics.probability_of_improvement`),
  with its interval.
- **Verdicts, with Welch's t-test** at the number of seeds there is: the 95% confidence interval
  of a difference of means (:func:`welch`, :func:`contrast`, :func:`paired`) and the minimum
  difference such a test detects with 80% power (:func:`minimum_detectable_difference`), which
  is how ``results.md`` states the power of every comparison.

Every bootstrap draws from ``numpy.random.RandomState(BOOTSTRAP_SEED)``, afresh for each
estimate, so that a report is reproducible number for number and one estimate does not depend
on which were computed before it (rliable's bootstrap of two score arrays, for the probability
of improvement, draws from NumPy's global generator whatever it is given: that generator is
seeded the same way for the call and restored afterwards). rliable's ``create_performance_profile`` takes no seed; the
profiles are computed as it computes them (its ``score_distributions`` through
``get_interval_estimates``) with the seed.

rliable is imported on first use (:func:`require_rliable`); it is in the ``plots`` extra.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Hashable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np
from scipy import optimize
from scipy import stats as scipy_stats

#: Seed of every bootstrap (a fresh ``RandomState`` per estimate).
BOOTSTRAP_SEED = 0
#: Bootstrap replications of every interval.
BOOTSTRAP_REPS = 2000
#: Coverage of every confidence interval.
CONFIDENCE = 0.95
#: Two-sided significance level of the tests, and the power at which the minimum detectable
#: difference is stated.
SIGNIFICANCE = 0.05
POWER = 0.8
#: Seeds per cell below which ``results.md`` says that the intervals are wide.
FEW_SEEDS = 5

#: The key of a score matrix (a suite, or a ``(condition, model)`` cell), kept in the results.
Key = TypeVar("Key", bound=Hashable)


def require_rliable() -> tuple[Any, Any]:
    """``(rliable.library, rliable.metrics)``, imported now.

    :raises ImportError: naming the extra that installs it.
    """
    try:
        from rliable import library, metrics
    except ImportError as error:
        raise ImportError(
            "the reproduction's statistics need rliable (IQM, stratified-bootstrap intervals, performance "
            "profiles, probability of improvement): pip install -e '.[plots]' (or '.[dev]')"
        ) from error
    return library, metrics


def _random_state() -> np.random.RandomState:
    return np.random.RandomState(BOOTSTRAP_SEED)


@dataclass(frozen=True)
class Interval:
    """A point estimate with its confidence interval, from ``n`` runs (per model and task)."""

    estimate: float
    low: float
    high: float
    n: int

    def text(self, digits: int = 2) -> str:
        """``estimate [low, high]``."""
        if not np.isfinite(self.estimate):
            return "-"
        return f"{self.estimate:.{digits}f} [{self.low:.{digits}f}, {self.high:.{digits}f}]"

    def as_dict(self) -> dict[str, float]:
        """Plain data (``claims.json``, ``statistics.json``)."""
        return {"estimate": self.estimate, "low": self.low, "high": self.high, "n": self.n}


def _bootstrap(score_dict: Mapping[Key, Any], func: Callable[..., np.ndarray]) -> dict[Key, tuple[Any, Any]]:
    library, _ = require_rliable()
    out: dict[Key, tuple[Any, Any]] = {}
    for key, scores in score_dict.items():
        # rliable's StratifiedIndependentBootstrap (two score arrays) draws from NumPy's global
        # generator whatever its random_state: seed that too, and give it back as it was.
        saved = np.random.get_state()  # noqa: NPY002 - rliable draws from the legacy global generator
        np.random.seed(BOOTSTRAP_SEED)  # noqa: NPY002
        try:
            with warnings.catch_warnings():
                # arch deprecates its random_state argument, which rliable passes on; the seed is what matters.
                warnings.simplefilter("ignore")
                points, intervals = library.get_interval_estimates(
                    {key: scores},
                    func,
                    reps=BOOTSTRAP_REPS,
                    confidence_interval_size=CONFIDENCE,
                    random_state=_random_state(),
                )
        finally:
            np.random.set_state(saved)  # noqa: NPY002
        out[key] = (points[key], intervals[key])
    return out


def iqm(scores: np.ndarray) -> np.floating:
    """The interquartile mean of every score: :func:`rliable.metrics.aggregate_iqm` (SciPy's
    ``trim_mean(scores, 0.25, axis=None)``), computed as ``trim_mean`` computes it (the same
    partition and the same mean, so the same number to the last bit) without SciPy's per-call
    argument handling, which took most of a report's bootstrap time (a test checks that the two
    agree). NaN for no scores or a NaN among them (SciPy's ``nan_policy="propagate"``)."""
    values = np.asarray(scores, dtype=float).reshape(-1)
    if values.size == 0 or np.isnan(values).any():
        return np.float64(np.nan)
    low = int(0.25 * values.size)
    high = values.size - low
    return np.mean(np.partition(values, (low, high - 1))[low:high], axis=0)


def iqm_intervals(score_dict: Mapping[Key, np.ndarray]) -> dict[Key, Interval]:
    """IQM (:func:`iqm`) and its stratified-bootstrap interval of each ``(runs x tasks)`` score matrix."""
    require_rliable()
    kept = {key: np.asarray(scores, dtype=float) for key, scores in score_dict.items() if np.size(scores)}
    estimates = _bootstrap(kept, lambda scores: np.array([iqm(scores)]))
    return {
        key: Interval(float(point[0]), float(ci[0][0]), float(ci[1][0]), int(kept[key].shape[0]))
        for key, (point, ci) in estimates.items()
    }


def improvement_probability(x: np.ndarray, y: np.ndarray) -> float:
    """``mean over tasks of P(X > Y) + P(X = Y) / 2``: :func:`rliable.metrics.probability_of_improvement`
    (its Mann-Whitney U over ``runs_x * runs_y``), computed with array comparisons instead of one
    SciPy call per task, so that thousands of bootstrap replications take a fraction of a second
    (a test checks that the two agree)."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    greater = (x[:, None, :] > y[None, :, :]).mean(axis=(0, 1))
    equal = (x[:, None, :] == y[None, :, :]).mean(axis=(0, 1))
    return float(np.mean(greater + 0.5 * equal))


def probability_of_improvement(x: np.ndarray, y: np.ndarray) -> Interval:
    """P(X > Y) averaged over tasks, with its stratified-bootstrap interval.

    The point estimate is :func:`rliable.metrics.probability_of_improvement`; the bootstrap
    (rliable's ``StratifiedIndependentBootstrap`` through ``get_interval_estimates``) evaluates
    the same quantity as :func:`improvement_probability`.

    :param x: ``(runs_x, tasks)`` scores of model X.
    :param y: ``(runs_y, tasks)`` scores of model Y, the same tasks in the same order.
    """
    _, metrics = require_rliable()
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    _, ci = _bootstrap({"pair": [x, y]}, lambda a, b: np.array([improvement_probability(a, b)]))["pair"]
    point = float(metrics.probability_of_improvement(x, y))
    return Interval(point, float(ci[0][0]), float(ci[1][0]), int(min(x.shape[0], y.shape[0])))


def score_distribution(scores: np.ndarray, taus: np.ndarray) -> np.ndarray:
    """The fraction of ``scores`` above each tau: :func:`rliable.library.score_distributions`
    (``np.vectorize`` of ``np.mean(scores > tau)`` over the taus) in one comparison. A mean of
    zeros and ones is their count over their number, exact in any order of summation, so the
    two agree to the last bit (a test checks it); this is many times faster inside a bootstrap."""
    values = np.asarray(scores, dtype=float).reshape(-1)
    above = values[None, :] > np.asarray(taus, dtype=float).reshape(-1)[:, None]
    return above.sum(axis=1) / float(values.size)


def performance_profiles(
    score_dict: Mapping[str, np.ndarray], taus: np.ndarray
) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Score distributions (the fraction of runs with a normalised score above each tau) with intervals.

    :return: ``{model: (profile, low, high)}``, each of ``len(taus)``.
    """
    require_rliable()
    taus = np.asarray(taus, dtype=float)
    estimates = _bootstrap(
        {k: np.asarray(v, dtype=float) for k, v in score_dict.items() if np.size(v)},
        lambda scores: score_distribution(scores, taus),
    )
    return {
        key: (np.asarray(point, dtype=float), np.asarray(ci[0], dtype=float), np.asarray(ci[1], dtype=float))
        for key, (point, ci) in estimates.items()
    }


def bootstrap_mean_band(values: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean and 95% percentile-bootstrap interval over the rows (seeds) of ``(seeds, points)``.

    NumPy only, for learning-curve bands (many points); the same seed as every other interval.
    """
    values = np.asarray(values, dtype=float)
    mean = values.mean(axis=0)
    if values.shape[0] < 2:
        return mean, mean.copy(), mean.copy()
    rng = _random_state()
    draws = rng.randint(0, values.shape[0], size=(BOOTSTRAP_REPS, values.shape[0]))
    means = values[draws].mean(axis=1)
    tail = (1 - CONFIDENCE) / 2 * 100
    return mean, np.percentile(means, tail, axis=0), np.percentile(means, 100 - tail, axis=0)


# -- tests --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Difference:
    """A difference (or contrast) of means with its t-based confidence interval and power.

    :param estimate: the difference, oriented as claimed (positive: the claim holds).
    :param se: its standard error.
    :param df: degrees of freedom (Welch-Satterthwaite, or n - 1 for paired differences).
    :param low: lower end of the :data:`CONFIDENCE` interval.
    :param high: upper end.
    :param p: two-sided p-value.
    :param n: the seeds of the smallest group.
    :param mdd: the smallest difference the test detects with :data:`POWER` at :data:`SIGNIFICANCE`
        (at this spread and n).
    :param method: ``"welch"``, ``"contrast"`` or ``"paired"``.
    """

    estimate: float
    se: float
    df: float
    low: float
    high: float
    p: float
    n: int
    mdd: float
    method: str

    @property
    def available(self) -> bool:
        """Whether there are enough seeds for an interval (two or more in every group)."""
        return self.n >= 2 and np.isfinite(self.low) and np.isfinite(self.high)

    def as_dict(self) -> dict[str, float | int | str]:
        """Plain data (``claims.json``)."""
        return {
            "method": self.method,
            "estimate": self.estimate,
            "se": self.se,
            "df": self.df,
            "ci_low": self.low,
            "ci_high": self.high,
            "p": self.p,
            "n": self.n,
            "mdd_80": self.mdd,
        }


def minimum_detectable_difference(
    se: float, df: float, significance: float = SIGNIFICANCE, power: float = POWER
) -> float:
    """The true difference that a two-sided t-test with this ``se`` and ``df`` detects with ``power``.

    Exact for the t-test: the noncentrality ``delta / se`` at which a noncentral t with ``df``
    degrees of freedom exceeds the critical value with probability ``power`` (the spread is
    taken as observed). NaN without a finite ``se`` or ``df``.
    """
    if not (np.isfinite(se) and np.isfinite(df)) or df <= 0:
        return math.nan
    if se == 0:
        return 0.0
    if df > 1000:  # the noncentral t is the normal here (and SciPy's nct loses precision)
        return float((scipy_stats.norm.ppf(1 - significance / 2) + scipy_stats.norm.ppf(power)) * se)
    critical = scipy_stats.t.ppf(1 - significance / 2, df)

    def shortfall(noncentrality: float) -> float:
        # SciPy's far lower tail can come out NaN; it is then negligible.
        lower = np.nan_to_num(scipy_stats.nct.cdf(-critical, df, noncentrality), nan=0.0)
        return float(scipy_stats.nct.sf(critical, df, noncentrality) + lower - power)

    upper = critical + 10.0
    while shortfall(upper) < 0 and upper < 1e7:
        upper *= 2
    return float(optimize.brentq(shortfall, 0.0, upper) * se)


def _unavailable(estimate: float, n: int, method: str) -> Difference:
    return Difference(estimate, math.nan, math.nan, math.nan, math.nan, math.nan, n, math.nan, method)


def _from_t(estimate: float, se: float, df: float, n: int, method: str) -> Difference:
    if se == 0:
        p = 1.0 if estimate == 0 else 0.0
        return Difference(estimate, 0.0, df, estimate, estimate, p, n, 0.0, method)
    half = float(scipy_stats.t.ppf(1 - (1 - CONFIDENCE) / 2, df)) * se
    p = float(2 * scipy_stats.t.sf(abs(estimate / se), df))
    mdd = minimum_detectable_difference(se, df)
    return Difference(
        float(estimate), float(se), float(df), estimate - half, estimate + half, p, n, mdd, method
    )


def _clean(values: Sequence[float] | np.ndarray) -> np.ndarray:
    array = np.asarray([v for v in values if v is not None and np.isfinite(v)], dtype=float)
    return array


def contrast(
    groups: Sequence[tuple[Sequence[float] | np.ndarray, float]], method: str = "contrast"
) -> Difference:
    """Welch's test of a linear contrast ``sum_k c_k mean_k`` of independent groups.

    Standard error ``sqrt(sum c_k^2 s_k^2 / n_k)`` and Welch-Satterthwaite degrees of freedom;
    for two groups with coefficients (1, -1) this is Welch's two-sample t-test.

    :param groups: ``(per-seed values, coefficient)`` of each group.
    """
    arrays = [(_clean(values), float(coefficient)) for values, coefficient in groups]
    n = min(a.size for a, _ in arrays) if arrays else 0
    estimate = float(sum(c * a.mean() for a, c in arrays)) if n else math.nan
    if n < 2:
        return _unavailable(estimate, n, method)
    terms = [c * c * a.var(ddof=1) / a.size for a, c in arrays]
    variance = sum(terms)
    if variance == 0:
        return _from_t(estimate, 0.0, float(sum(a.size - 1 for a, _ in arrays)), n, method)
    df = variance**2 / sum(term**2 / (a.size - 1) for term, (a, _) in zip(terms, arrays) if term > 0)
    return _from_t(estimate, math.sqrt(variance), float(df), n, method)


def welch(a: Sequence[float], b: Sequence[float]) -> Difference:
    """Welch's two-sample t-test of ``mean(a) - mean(b)`` (``scipy.stats.ttest_ind(equal_var=False)``)
    with its confidence interval and minimum detectable difference."""
    x, y = _clean(a), _clean(b)
    result = contrast([(x, 1.0), (y, -1.0)], method="welch")
    if result.available and result.se > 0:
        # The p-value as SciPy computes it (the interval and the power use the same t and df).
        test = scipy_stats.ttest_ind(x, y, equal_var=False)
        result = Difference(**{**result.__dict__, "p": float(test.pvalue)})
    return result


def paired(a: Sequence[float], b: Sequence[float]) -> Difference:
    """Paired t-test of ``mean(a - b)`` over the pairs (the same runs measured twice)."""
    x, y = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    keep = np.isfinite(x) & np.isfinite(y)
    differences = x[keep] - y[keep]
    n = int(differences.size)
    estimate = float(differences.mean()) if n else math.nan
    if n < 2:
        return _unavailable(estimate, n, "paired")
    se = float(differences.std(ddof=1) / math.sqrt(n))
    return _from_t(estimate, se, float(n - 1), n, "paired")


def normalisers(
    cell_means: Mapping[str, Mapping[str, float]], random: Mapping[str, float]
) -> dict[str, dict[str, Any]]:
    """Per condition, the returns that map to 0 and 1: ``(x - low) / (high - low)``.

    ``high`` is the best cell's mean final return in that condition; ``low`` is the return of
    random actions when there is one below ``high``, else the worst cell's mean. A condition
    whose cells all have one mean is left out (no scale).

    :param cell_means: ``{condition: {model: mean final return}}``.
    :param random: ``{condition: random-action return}``.
    :return: ``{condition: {"low", "high", "low_is"}}`` (``low_is``: ``"random actions"`` or ``"worst cell"``).
    """
    out: dict[str, dict[str, Any]] = {}
    for condition, means in cell_means.items():
        values = [v for v in means.values() if np.isfinite(v)]
        if not values:
            continue
        high = max(values)
        reference = random.get(condition)
        if reference is not None and np.isfinite(reference) and reference < high:
            low, low_is = float(reference), "random actions"
        else:
            low, low_is = min(values), "worst cell"
        if high - low > 1e-9:
            out[condition] = {"low": float(low), "high": float(high), "low_is": low_is}
    return out
