"""The statistics of a results folder: interval estimates with rliable, tests with SciPy.

Two kinds of numbers, used for two purposes:

- **Descriptive, with rliable** (Agarwal et al. 2021, "Deep RL at the edge of the statistical
  precipice"): the interquartile mean (IQM, :func:`rliable.metrics.aggregate_iqm`) with a 95%
  stratified-bootstrap confidence interval (:func:`rliable.library.get_interval_estimates`) of
  the final return and of the AUC, per cell and aggregated over the conditions of a suite (on
  returns normalised per condition, :func:`normalisers`); performance profiles (the score
  distribution of :func:`rliable.library.create_performance_profile`); and the probability of
  improvement of one model over another (:func:`rliable.metrics.probability_of_improvement`),
  with its interval. Next to every IQM, the mean, the median and the share of scores below the
  reference that random actions set (:class:`Descriptive`): the IQM trims the lowest quarter of
  the scores, so it does not move when a few seeds collapse; the mean and that share do.
- **Verdicts, with Welch's t-test** at the number of seeds there is: the confidence interval
  of a difference of means at any coverage (:func:`welch`, :func:`contrast`, :func:`paired`,
  :meth:`Difference.interval`) and the minimum difference such a test detects with 80% power
  (:func:`minimum_detectable_difference`), which is how ``results.md`` states the power of every
  comparison. Holm's step-down procedure (:func:`holm`) corrects a family of such tests for
  their number.
- **A rank-based check of every verdict**: a stratified-bootstrap interval of the same contrast
  of medians instead of means (:func:`median_contrast`, :func:`paired_median`), with a bootstrap
  p-value (:class:`BootstrapTest`), which a few outlying seeds move far less than a mean.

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
from collections.abc import Callable, Hashable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any, Protocol, TypeVar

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


@dataclass(frozen=True)
class Descriptive:
    """Mean, median and share below a reference of the scores that an IQM is taken over.

    :param mean: the mean of every score.
    :param median: the median of every score.
    :param share_below: the share of the scores strictly below the reference (NaN without one).
    """

    mean: float
    median: float
    share_below: float

    @classmethod
    def of(cls, scores: np.ndarray, reference: float | None = None) -> Descriptive:
        """Of every entry of ``scores`` (one cell's seeds, or a ``runs x tasks`` matrix).

        :param scores: the scores, of any shape.
        :param reference: the score below which a run counts as failed: a condition's random-action
            return, or 0 for normalised scores; ``None`` (or NaN) gives no share.
        """
        values = np.asarray(scores, dtype=float).reshape(-1)
        if values.size == 0:
            return cls(math.nan, math.nan, math.nan)
        judged = reference is not None and np.isfinite(reference)
        share = float(np.mean(values < reference)) if judged else math.nan
        return cls(float(np.mean(values)), float(np.median(values)), share)

    def text(self, digits: int = 2, share: bool = True) -> str:
        """``mean / median / share below`` (``0.43 / 0.98 / 15%``; ``-`` for a share without a
        reference); without ``share``, ``mean / median``."""
        if not np.isfinite(self.mean):
            return "-"
        parts = [f"{self.mean:.{digits}f}", f"{self.median:.{digits}f}"]
        if share:
            parts.append(self.share_text())
        return " / ".join(parts)

    def share_text(self) -> str:
        """The share below the reference in percent (``15%``), ``-`` without a reference."""
        return f"{self.share_below:.0%}" if np.isfinite(self.share_below) else "-"

    def as_dict(self) -> dict[str, float]:
        """Plain data (``statistics.json``)."""
        return {"mean": self.mean, "median": self.median, "share_below": self.share_below}


@contextmanager
def _seeded_rliable() -> Iterator[None]:
    # rliable's StratifiedIndependentBootstrap (two score arrays) draws from NumPy's global
    # generator whatever its random_state: seed that too, and give it back as it was.
    saved = np.random.get_state()  # noqa: NPY002 - rliable draws from the legacy global generator
    np.random.seed(BOOTSTRAP_SEED)  # noqa: NPY002
    try:
        with warnings.catch_warnings():
            # arch deprecates its random_state argument, which rliable passes on; the seed is what matters.
            warnings.simplefilter("ignore")
            yield
    finally:
        np.random.set_state(saved)  # noqa: NPY002


def _bootstrap(score_dict: Mapping[Key, Any], func: Callable[..., np.ndarray]) -> dict[Key, tuple[Any, Any]]:
    library, _ = require_rliable()
    out: dict[Key, tuple[Any, Any]] = {}
    for key, scores in score_dict.items():
        with _seeded_rliable():
            points, intervals = library.get_interval_estimates(
                {key: scores},
                func,
                reps=BOOTSTRAP_REPS,
                confidence_interval_size=CONFIDENCE,
                random_state=_random_state(),
            )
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


def improvement_test(x: np.ndarray, y: np.ndarray) -> BootstrapTest:
    """P(X > Y) averaged over tasks, with its stratified-bootstrap replicates, tested against 0.5.

    The point estimate is :func:`rliable.metrics.probability_of_improvement`; the replicates are
    those of rliable's ``StratifiedIndependentBootstrap`` (each model's runs resampled on their
    own, as ``get_interval_estimates`` draws them), evaluating the same quantity as
    :func:`improvement_probability`.

    :param x: ``(runs_x, tasks)`` scores of model X.
    :param y: ``(runs_y, tasks)`` scores of model Y, the same tasks in the same order.
    """
    library, metrics = require_rliable()
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    with _seeded_rliable():
        resampler = library.StratifiedIndependentBootstrap(x, y, random_state=_random_state())
        replicates = resampler.apply(lambda a, b: np.array([improvement_probability(a, b)]), BOOTSTRAP_REPS)
    point = float(metrics.probability_of_improvement(x, y))
    n = int(min(x.shape[0], y.shape[0]))
    return BootstrapTest(point, replicates[:, 0], n, "probability of improvement", null=0.5)


def probability_of_improvement(x: np.ndarray, y: np.ndarray) -> Interval:
    """P(X > Y) averaged over tasks, with its :data:`CONFIDENCE` stratified-bootstrap interval
    (:func:`improvement_test`; the interval of rliable's ``get_interval_estimates``).

    :param x: ``(runs_x, tasks)`` scores of model X.
    :param y: ``(runs_y, tasks)`` scores of model Y, the same tasks in the same order.
    """
    return improvement_test(x, y).as_interval()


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


class Test(Protocol):
    """What a verdict needs of a test: an estimate, its null value, a two-sided p-value and an
    interval at any coverage (:class:`Difference`, :class:`BootstrapTest`)."""

    @property
    def estimate(self) -> float:
        """The statistic, oriented as claimed."""

    @property
    def null(self) -> float:
        """Its value under no difference."""

    @property
    def p(self) -> float:
        """Two-sided p-value against :attr:`null`."""

    @property
    def available(self) -> bool:
        """Whether there are enough seeds for an interval."""

    def interval(self, confidence: float = CONFIDENCE) -> tuple[float, float]:
        """``(low, high)`` of the interval with this coverage."""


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
    def null(self) -> float:
        """A difference of means is 0 under no difference."""
        return 0.0

    @property
    def available(self) -> bool:
        """Whether there are enough seeds for an interval (two or more in every group)."""
        return self.n >= 2 and np.isfinite(self.low) and np.isfinite(self.high)

    def interval(self, confidence: float = CONFIDENCE) -> tuple[float, float]:
        """The t-interval of the difference with this coverage (NaN without a standard error)."""
        return _t_interval(self.estimate, self.se, self.df, confidence)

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


def _t_interval(estimate: float, se: float, df: float, confidence: float) -> tuple[float, float]:
    if not (np.isfinite(se) and np.isfinite(df)):
        return math.nan, math.nan
    if se == 0:
        return estimate, estimate
    half = float(scipy_stats.t.ppf(1 - (1 - confidence) / 2, df)) * se
    return estimate - half, estimate + half


def _unavailable(estimate: float, n: int, method: str) -> Difference:
    return Difference(estimate, math.nan, math.nan, math.nan, math.nan, math.nan, n, math.nan, method)


def _from_t(estimate: float, se: float, df: float, n: int, method: str) -> Difference:
    if se == 0:
        p = 1.0 if estimate == 0 else 0.0
        return Difference(estimate, 0.0, df, estimate, estimate, p, n, 0.0, method)
    p = float(2 * scipy_stats.t.sf(abs(estimate / se), df))
    mdd = minimum_detectable_difference(se, df)
    low, high = _t_interval(estimate, se, df, CONFIDENCE)
    return Difference(float(estimate), float(se), float(df), low, high, p, n, mdd, method)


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


def _paired_differences(a: Sequence[float], b: Sequence[float]) -> np.ndarray:
    # ``a - b`` over the pairs where both values are finite.
    x, y = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    keep = np.isfinite(x) & np.isfinite(y)
    return x[keep] - y[keep]


def paired(a: Sequence[float], b: Sequence[float]) -> Difference:
    """Paired t-test of ``mean(a - b)`` over the pairs (the same runs measured twice)."""
    differences = _paired_differences(a, b)
    n = int(differences.size)
    estimate = float(differences.mean()) if n else math.nan
    if n < 2:
        return _unavailable(estimate, n, "paired")
    se = float(differences.std(ddof=1) / math.sqrt(n))
    return _from_t(estimate, se, float(n - 1), n, "paired")


@dataclass(frozen=True)
class BootstrapTest:
    """A statistic with its bootstrap replicates: percentile intervals at any coverage and a
    two-sided bootstrap p-value against :attr:`null`.

    :param estimate: the statistic on the data, oriented as claimed.
    :param replicates: its value on each of the :data:`BOOTSTRAP_REPS` resamples.
    :param n: the seeds of the smallest group (or pairs).
    :param method: ``"median difference"``, ``"median contrast"``, ``"paired median"`` or
        ``"probability of improvement"``.
    :param null: the statistic's value under no difference (0, or 0.5 for a probability of improvement).
    """

    estimate: float
    replicates: np.ndarray = field(repr=False, compare=False)
    n: int
    method: str
    null: float = 0.0

    @property
    def available(self) -> bool:
        """Whether there are enough seeds for an interval (two or more in every group)."""
        return self.n >= 2 and np.isfinite(self.estimate) and self.replicates.size > 0

    def interval(self, confidence: float = CONFIDENCE) -> tuple[float, float]:
        """The percentile interval with this coverage (NaN when not :attr:`available`)."""
        if not self.available:
            return math.nan, math.nan
        tail = (1 - confidence) / 2 * 100
        low, high = np.percentile(self.replicates, [tail, 100 - tail])
        return float(low), float(high)

    @property
    def low(self) -> float:
        """Lower end of the :data:`CONFIDENCE` interval."""
        return self.interval()[0]

    @property
    def high(self) -> float:
        """Upper end of the :data:`CONFIDENCE` interval."""
        return self.interval()[1]

    @property
    def p(self) -> float:
        """``2 x min(share of replicates <= null, share >= null)``, at most 1 (NaN when not :attr:`available`)."""
        if not self.available:
            return math.nan
        below = float(np.mean(self.replicates <= self.null))
        above = float(np.mean(self.replicates >= self.null))
        return min(1.0, 2 * min(below, above))

    def as_interval(self) -> Interval:
        """The estimate with its :data:`CONFIDENCE` interval."""
        return Interval(self.estimate, self.low, self.high, self.n)

    def as_dict(self) -> dict[str, float | int | str]:
        """Plain data (``claims.json``)."""
        return {
            "method": self.method,
            "estimate": self.estimate,
            "null": self.null,
            "ci_low": self.low,
            "ci_high": self.high,
            "p": self.p,
            "n": self.n,
            "bootstrap_reps": int(self.replicates.size),
        }


def median_contrast(
    groups: Sequence[tuple[Sequence[float] | np.ndarray, float]], method: str = "median contrast"
) -> BootstrapTest:
    """The contrast ``sum_k c_k median_k`` of independent groups, with its stratified bootstrap.

    Each group's seeds are resampled on their own (``randint`` draws of a fresh
    ``RandomState(BOOTSTRAP_SEED)``, group after group in the order given), so the replicates are
    those of :func:`contrast` with medians for means.

    :param groups: ``(per-seed values, coefficient)`` of each group.
    """
    arrays = [(_clean(values), float(coefficient)) for values, coefficient in groups]
    n = min(a.size for a, _ in arrays) if arrays else 0
    if n == 0:
        return BootstrapTest(math.nan, np.empty(0), n, method)
    estimate = float(sum(c * np.median(a) for a, c in arrays))
    if n < 2:
        return BootstrapTest(estimate, np.empty(0), n, method)
    rng = _random_state()
    replicates = np.zeros(BOOTSTRAP_REPS)
    for a, c in arrays:
        draws = rng.randint(0, a.size, size=(BOOTSTRAP_REPS, a.size))
        replicates += c * np.median(a[draws], axis=1)
    return BootstrapTest(estimate, replicates, n, method)


def median_difference(a: Sequence[float], b: Sequence[float]) -> BootstrapTest:
    """``median(a) - median(b)`` of two independent groups with its stratified bootstrap
    (:func:`median_contrast`), the rank-based check of :func:`welch`."""
    return median_contrast([(a, 1.0), (b, -1.0)], method="median difference")


def paired_median(a: Sequence[float], b: Sequence[float]) -> BootstrapTest:
    """The median of the paired differences ``a - b``, with a bootstrap of the pairs (fresh
    ``RandomState(BOOTSTRAP_SEED)``), the rank-based check of :func:`paired`."""
    differences = _paired_differences(a, b)
    n = int(differences.size)
    estimate = float(np.median(differences)) if n else math.nan
    if n < 2:
        return BootstrapTest(estimate, np.empty(0), n, "paired median")
    draws = _random_state().randint(0, n, size=(BOOTSTRAP_REPS, n))
    return BootstrapTest(estimate, np.median(differences[draws], axis=1), n, "paired median")


def holm(p_values: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    """Holm's step-down correction of a family of ``m`` two-sided tests.

    The p-values are taken in increasing order (ties in the order given); the one at step ``k``
    (1-based) is tested at ``significance / (m - k + 1)`` and rejected only if every one before
    it was. Its adjusted p-value is the running maximum of ``min(1, (m - j + 1) p_(j))`` over the
    steps ``j <= k``: it is rejected at level ``significance`` exactly when that is at most
    ``significance``.

    :param p_values: the family's p-values (all finite).
    :return: ``(adjusted p-values, step of each)``, in the order given.
    """
    p = np.asarray(p_values, dtype=float)
    order = np.argsort(p, kind="stable")
    steps = np.empty(p.size, dtype=int)
    steps[order] = np.arange(1, p.size + 1)
    adjusted = np.empty(p.size)
    adjusted[order] = np.maximum.accumulate(np.minimum(1.0, (p.size - np.arange(p.size)) * p[order]))
    return adjusted, steps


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
