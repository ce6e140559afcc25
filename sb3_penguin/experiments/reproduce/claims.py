"""The paper's claims (reference.md section 1), and two ablation checks, as tests on the aggregated results.

**The rule.** Every claim is a list of directional comparisons, each a difference ``d`` of
means across seeds, oriented so that ``d > 0`` is what the paper claims, with its 95%
confidence interval from Welch's t-test at the number of seeds there is
(``scipy.stats.ttest_ind(equal_var=False)``; Welch-Satterthwaite degrees of freedom for the
contrast of four cells in C2; a paired t-test for alpha at the start and the end of the same
runs). A comparison *supports* when its interval lies above 0, *contradicts* when it lies below
0, and is a *tie* otherwise (equivalently: a two-sided test at the 5% level); with fewer than 2
seeds on either side there is no interval and it is *n/a*. For alpha (C6-C8) the difference
must also exceed 0.05 (``ALPHA_MIN_EFFECT``) to count: a consistent change of alpha by 0.01 is
not what the paper describes. The ablation checks A1 and A2 compare PEnGUiN with Blend and RPP
by the probability of improvement over the 8 MPE conditions (rliable, stratified-bootstrap 95%
interval): they support when the interval lies above 0.5 and contradict when it lies below. A
claim **supports** when every comparison supports, **contradicts** when any comparison
contradicts, and is **inconclusive** otherwise (ties, n/a or missing runs). "Best or tied"
claims support when no comparison contradicts and, in every condition, at least one supports
(so that noise alone cannot support them). **Power**: every comparison states the smallest true
difference its test detects with 80% power at the 5% level, at the observed spread and n
("MDD"); a tie whose MDD is large says little.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sb3_penguin import registry
from sb3_penguin.experiments.reproduce import statistics
from sb3_penguin.experiments.reproduce.presets import GRAPH_MODELS, HAND_ALPHA_MODEL, HIGHWAY_IDS, MPE_IDS
from sb3_penguin.experiments.reproduce.statistics import Difference, Interval

#: Smallest change of alpha (in [0, 1]) that a comparison of alphas counts as a difference.
ALPHA_MIN_EFFECT = 0.05
#: Display name of every model label (:attr:`sb3_penguin.registry.Model.label`).
MODEL_NAMES: dict[str, str] = {row.name: row.label for row in registry.ROWS}
#: ``metrics[metric][(condition, model)][seed] = value``
Metrics = Mapping[str, Mapping[tuple[str, str], Mapping[int, float]]]
VERDICTS = ("better", "worse", "tie", "n/a")


def model_name(model: str) -> str:
    """Display name of a model label."""
    return MODEL_NAMES.get(model, model)


@dataclass(frozen=True)
class Stat:
    """Mean, standard error and number of seeds of one quantity."""

    mean: float
    se: float
    n: int

    @classmethod
    def of(cls, values: Sequence[float]) -> Stat:
        """From per-seed values (s.e. = sample std / sqrt(n); NaN with one seed)."""
        array = np.asarray([v for v in values if v is not None and np.isfinite(v)], dtype=float)
        if array.size == 0:
            return cls(math.nan, math.nan, 0)
        se = float(array.std(ddof=1) / np.sqrt(array.size)) if array.size > 1 else math.nan
        return cls(float(array.mean()), se, int(array.size))

    def text(self, digits: int = 2) -> str:
        """``mean ± se`` (``mean (1 seed)`` without an s.e.)."""
        if self.n == 0:
            return "-"
        if self.n < 2 or not np.isfinite(self.se):
            return f"{self.mean:.{digits}f} (1 seed)"
        return f"{self.mean:.{digits}f} ± {self.se:.{digits}f}"


def verdict_of(test: Difference, min_effect: float = 0.0) -> str:
    """``better``/``worse``/``tie``/``n/a`` of a difference oriented as claimed, from its interval.

    :param test: the difference and its confidence interval.
    :param min_effect: differences of at most this size are ties whatever their interval.
    """
    if not test.available:
        return "n/a"
    if abs(test.estimate) <= min_effect:
        return "tie"
    if test.low > 0:
        return "better"
    if test.high < 0:
        return "worse"
    return "tie"


def improvement_verdict(interval: Interval) -> str:
    """``better``/``worse``/``tie``/``n/a`` of a probability of improvement, from its interval around 0.5."""
    if interval.n < 2 or not np.isfinite(interval.low):
        return "n/a"
    if interval.low > 0.5:
        return "better"
    if interval.high < 0.5:
        return "worse"
    return "tie"


@dataclass
class Comparison:
    """One directional comparison: ``left`` vs ``right``, claimed ``left - right > 0``
    (a probability of improvement: claimed above 0.5)."""

    group: str
    label: str
    left: Stat
    right: Stat
    verdict: str
    test: Difference | None = None
    improvement: Interval | None = None

    def text(self) -> str:
        """One line with the numbers."""
        if self.improvement is not None:
            p = self.improvement
            return (
                f"{self.label}: P(improvement) = {p.text()} (n = {p.n} seeds per condition; 0.5 = no "
                f"difference) -> {self.verdict}"
            )
        test = self.test
        assert test is not None
        sides = f"{self.left.text()} vs {self.right.text()}" if self.left.n else "(paired)"
        if not test.available:
            return f"{self.label}: {sides}, d = {test.estimate:+.2f}, fewer than 2 seeds -> {self.verdict}"
        return (
            f"{self.label}: {sides}, d = {test.estimate:+.2f} [95% CI {test.low:+.2f}, {test.high:+.2f}], "
            f"{'paired t' if test.method == 'paired' else 'Welch t'}({test.df:.1f}), p = {test.p:.2g}, "
            f"MDD = {test.mdd:.2f} -> {self.verdict}"
        )

    def as_dict(self) -> dict[str, Any]:
        """Plain data (``claims.json``)."""
        data: dict[str, Any] = {"group": self.group, "label": self.label, "verdict": self.verdict}
        data["left"] = {"mean": self.left.mean, "se": self.left.se, "n": self.left.n}
        data["right"] = {"mean": self.right.mean, "se": self.right.se, "n": self.right.n}
        if self.test is not None:
            data["test"] = self.test.as_dict()
        if self.improvement is not None:
            data["probability_of_improvement"] = self.improvement.as_dict()
        data["text"] = self.text()
        return data


@dataclass
class ClaimResult:
    """A claim, how it was tested, its comparisons and its verdict."""

    key: str
    claim: str
    test: str
    verdict: str = "not tested"
    comparisons: list[Comparison] = field(default_factory=list)
    missing: list[str] = field(default_factory=list)
    kind: str = "paper"

    def counts(self) -> str:
        """``k/n support, j contradict`` (plus missing)."""
        tally = {name: sum(c.verdict == name for c in self.comparisons) for name in VERDICTS}
        text = f"{tally['better']}/{len(self.comparisons)} support, {tally['worse']} contradict"
        text += f", {tally['tie']} tie, {tally['n/a']} n/a" if tally["tie"] or tally["n/a"] else ""
        return text + (f", {len(self.missing)} missing" if self.missing else "")

    def median_mdd(self) -> float:
        """Median minimum detectable difference of the comparisons with a test (NaN if none)."""
        values = [c.test.mdd for c in self.comparisons if c.test is not None and np.isfinite(c.test.mdd)]
        return float(np.median(values)) if values else math.nan

    def as_dict(self) -> dict[str, Any]:
        """Plain data (``claims.json``)."""
        return {
            "key": self.key,
            "kind": self.kind,
            "claim": self.claim,
            "test": self.test,
            "verdict": self.verdict,
            "counts": self.counts(),
            "median_mdd_80": self.median_mdd(),
            "comparisons": [comparison.as_dict() for comparison in self.comparisons],
            "missing": self.missing,
        }


class _Builder:
    def __init__(self, metrics: Metrics) -> None:
        self.metrics = metrics

    def values(self, metric: str, condition: str, model: str) -> Mapping[int, float] | None:
        found = self.metrics.get(metric, {}).get((condition, model))
        return found if found else None

    def stat(self, metric: str, condition: str, model: str) -> Stat | None:
        values = self.values(metric, condition, model)
        return Stat.of(list(values.values())) if values else None

    def independent(
        self,
        result: ClaimResult,
        group: str,
        label: str,
        metric: str,
        left: tuple[str, str],
        right: tuple[str, str],
        min_effect: float = 0.0,
    ) -> None:
        a, b = self.values(metric, *left), self.values(metric, *right)
        if a is None or b is None:
            result.missing.append(label)
            return
        test = statistics.welch(list(a.values()), list(b.values()))
        self._add(
            result, group, label, Stat.of(list(a.values())), Stat.of(list(b.values())), test, min_effect
        )

    def final_return_order(
        self,
        result: ClaimResult,
        conditions: tuple[str, ...],
        winners: tuple[str, ...],
        losers: tuple[str, ...],
        relation: str = ">",
    ) -> None:
        """One comparison of final return per condition and (winner, loser) pair: winner `relation` loser."""
        for cond in conditions:
            for winner in winners:
                for loser in losers:
                    label = f"{cond}: {model_name(winner)} {relation} {model_name(loser)}"
                    self.independent(result, cond, label, "final_return", (cond, winner), (cond, loser))

    def paired(
        self,
        result: ClaimResult,
        group: str,
        label: str,
        cell: tuple[str, str],
        left: str,
        right: str,
        min_effect: float = ALPHA_MIN_EFFECT,
    ) -> None:
        a, b = self.values(left, *cell), self.values(right, *cell)
        if a is None or b is None:
            result.missing.append(label)
            return
        seeds = sorted(set(a) & set(b))
        test = statistics.paired([a[s] for s in seeds], [b[s] for s in seeds])
        left_stat, right_stat = Stat.of([a[s] for s in seeds]), Stat.of([b[s] for s in seeds])
        self._add(result, group, label, left_stat, right_stat, test, min_effect)

    def gap_change(
        self, result: ClaimResult, group: str, label: str, model: str, base: str, other: str
    ) -> None:
        # (model - GNN) on the symmetric base minus (model - GNN) on the asymmetric variant.
        cells = [self.values("final_return", c, m) for c in (base, other) for m in (model, "gnn")]
        if any(c is None for c in cells):
            result.missing.append(label)
            return
        values = [list(c.values()) for c in cells if c is not None]
        test = statistics.contrast(list(zip(values, (1.0, -1.0, -1.0, 1.0))))
        stats = [Stat.of(v) for v in values]
        gap_base = Stat(
            stats[0].mean - stats[1].mean, math.hypot(stats[0].se, stats[1].se), min(stats[0].n, stats[1].n)
        )
        gap_other = Stat(
            stats[2].mean - stats[3].mean, math.hypot(stats[2].se, stats[3].se), min(stats[2].n, stats[3].n)
        )
        self._add(result, group, label, gap_base, gap_other, test)

    def improvement(
        self, result: ClaimResult, label: str, model: str, other: str, conditions: tuple[str, ...]
    ) -> None:
        """Probability of improvement of ``model`` over ``other`` in final return over ``conditions``."""
        x, y, used = improvement_matrices(self.metrics, "final_return", model, other, conditions)
        if not used:
            result.missing.append(label)
            return
        interval = statistics.probability_of_improvement(x, y)
        left = Stat.of(list(x.mean(axis=1)))
        right = Stat.of(list(y.mean(axis=1)))
        label = f"{label} ({len(used)} of {len(conditions)} conditions)"
        result.comparisons.append(
            Comparison("all", label, left, right, improvement_verdict(interval), improvement=interval)
        )
        if len(used) < len(conditions):
            result.missing += [
                f"{c}: {model_name(model)} vs {model_name(other)}" for c in conditions if c not in used
            ]

    @staticmethod
    def _add(
        result: ClaimResult,
        group: str,
        label: str,
        left: Stat,
        right: Stat,
        test: Difference,
        min_effect: float = 0.0,
    ) -> None:
        result.comparisons.append(
            Comparison(group, label, left, right, verdict_of(test, min_effect), test=test)
        )


def improvement_matrices(
    metrics: Metrics, metric: str, model: str, other: str, conditions: Sequence[str]
) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """``(runs x conditions)`` scores of two models on the conditions both have, for rliable.

    Each model keeps the seeds it has in every one of those conditions (rliable's matrices
    have one row per run).

    :return: ``(x, y, conditions used)``; empty arrays and ``[]`` if none.
    """
    table = metrics.get(metric, {})
    used = [c for c in conditions if table.get((c, model)) and table.get((c, other))]

    def matrix(name: str) -> np.ndarray:
        seeds = sorted(set.intersection(*(set(table[(c, name)]) for c in used))) if used else []
        return np.array([[table[(c, name)][s] for c in used] for s in seeds], dtype=float).reshape(
            len(seeds), len(used)
        )

    x, y = matrix(model), matrix(other)
    if x.shape[0] == 0 or y.shape[0] == 0:
        return x, y, []
    return x, y, used


def _strict(result: ClaimResult) -> ClaimResult:
    verdicts = [c.verdict for c in result.comparisons]
    if not verdicts:
        result.verdict = "not tested (no runs)"
    elif "worse" in verdicts:
        result.verdict = "contradicts"
    elif all(v == "better" for v in verdicts) and not result.missing:
        result.verdict = "supports"
    else:
        result.verdict = "inconclusive"
    return result


def _best_or_tied(result: ClaimResult) -> ClaimResult:
    verdicts = [c.verdict for c in result.comparisons]
    groups = {c.group for c in result.comparisons}
    ahead = {c.group for c in result.comparisons if c.verdict == "better"}
    if not verdicts:
        result.verdict = "not tested (no runs)"
    elif "worse" in verdicts:
        result.verdict = "contradicts"
    elif "n/a" not in verdicts and not result.missing and ahead == groups:
        result.verdict = "supports"
    else:
        result.verdict = "inconclusive"
    return result


NONE_IDS = ("Spread-v0", "Tag-v0")
MPE_CONDITIONS = MPE_IDS
#: The graph models PEnGUiN is compared with.
BASELINES = tuple(m for m in GRAPH_MODELS if m != "penguin")


def _c1(b: _Builder) -> ClaimResult:
    r = ClaimResult(
        "C1",
        "On the symmetric 'None' conditions EGNN and E2GN2 perform strongly (above the GNN).",
        "final return, E2GN2 > GNN and EGNN > GNN on Spread-v0 and Tag-v0",
    )
    b.final_return_order(r, NONE_IDS, ("e2gn2", "egnn"), ("gnn",))
    return _strict(r)


def _c2(b: _Builder) -> ClaimResult:
    r = ClaimResult(
        "C2",
        "EGNN and E2GN2 degrade under Bias and Safety.",
        "returns of different conditions are on different scales, so degradation is measured against the GNN "
        "(which the paper calls robust): (model - GNN) on None > (model - GNN) on Bias / Safety, final return "
        "(a contrast of four cells, Welch-Satterthwaite degrees of freedom)",
    )
    for base in NONE_IDS:
        stem = base.removesuffix("-v0")
        for asym in ("Bias", "Safety"):
            other = f"{stem}{asym}-v0"
            for model in ("e2gn2", "egnn"):
                label = f"{model_name(model)} - GNN: {base} > {other}"
                b.gap_change(r, other, label, model, base, other)
    return _strict(r)


def _c3(b: _Builder) -> ClaimResult:
    r = ClaimResult(
        "C3",
        "PEnGUiN is best or tied in every condition.",
        "final return, PEnGUiN vs E2GN2, EGNN and GNN on the 8 MPE conditions (best-or-tied rule)",
    )
    b.final_return_order(r, MPE_CONDITIONS, ("penguin",), BASELINES, ">=")
    return _best_or_tied(r)


def _c4(b: _Builder) -> ClaimResult:
    r = ClaimResult(
        "C4",
        "The GNN stays below PEnGUiN (in symmetric and asymmetric conditions alike).",
        "final return, PEnGUiN > GNN on the 8 MPE conditions",
    )
    b.final_return_order(r, MPE_CONDITIONS, ("penguin",), ("gnn",))
    return _strict(r)


def _c5(b: _Builder) -> ClaimResult:
    r = ClaimResult(
        "C5",
        "PEnGUiN is superior on the Decoy conditions.",
        "final return, PEnGUiN > E2GN2, EGNN and GNN on SpreadDecoy-v0 and TagDecoy-v0",
    )
    b.final_return_order(r, ("SpreadDecoy-v0", "TagDecoy-v0"), ("penguin",), BASELINES)
    return _strict(r)


def _c6(b: _Builder) -> ClaimResult:
    r = ClaimResult(
        "C6",
        "On Tag, the minimum alpha drops quickly on Safety and Decoy.",
        "PEnGUiN's min alpha (policy network, over the rollout's nodes): final < initial on TagSafety-v0 and "
        "TagDecoy-v0 (paired over seeds), and final below Tag-v0's final; 'quickly' is not tested",
    )
    for cond in ("TagSafety-v0", "TagDecoy-v0"):
        b.paired(
            r,
            cond,
            f"{cond}: min alpha initial > final",
            (cond, "penguin"),
            "alpha_first_min",
            "alpha_final_min",
        )
        b.independent(
            r,
            cond,
            f"final min alpha: Tag-v0 > {cond}",
            "alpha_final_min",
            ("Tag-v0", "penguin"),
            (cond, "penguin"),
            ALPHA_MIN_EFFECT,
        )
    return _strict(r)


def _c7(b: _Builder) -> ClaimResult:
    r = ClaimResult(
        "C7",
        "On the symmetric Tag, the mean alpha increases during training (towards 1).",
        "PEnGUiN's mean alpha on Tag-v0: final > initial, paired over seeds",
    )
    b.paired(
        r,
        "Tag-v0",
        "Tag-v0: mean alpha final > initial",
        ("Tag-v0", "penguin"),
        "alpha_final_mean",
        "alpha_first_mean",
    )
    return _strict(r)


def _c8(b: _Builder) -> ClaimResult:
    r = ClaimResult(
        "C8",
        "The Equivariance Estimator's alpha is low in the upper-right safety region on TagSafety.",
        "trained PEnGUiN's alpha for an agent node over a grid of [-1.5, 1.5]^2: mean outside x > 0, y > 0 > "
        "mean inside, paired over seeds",
    )
    b.paired(
        r,
        "TagSafety-v0",
        "TagSafety-v0: alpha outside > inside",
        ("TagSafety-v0", "penguin"),
        "heat_outside",
        "heat_inside",
    )
    return _strict(r)


def _c9(b: _Builder) -> ClaimResult:
    r = ClaimResult(
        "C9",
        "A hand-designed alpha (0 in x > 0, y > 0, else 1) improves sample efficiency on TagSafety.",
        "area under the learning curve (mean return over training), hand alpha > learned alpha on TagSafety-v0",
    )
    b.independent(
        r,
        "TagSafety-v0",
        "TagSafety-v0: AUC hand alpha > learned alpha",
        "auc",
        ("TagSafety-v0", HAND_ALPHA_MODEL),
        ("TagSafety-v0", "penguin"),
    )
    return _strict(r)


def _c10(b: _Builder) -> ClaimResult:
    r = ClaimResult(
        "C10",
        "On highway-env (racetrack, roundabout) PEnGUiN outperforms EGNN, E2GN2 and GNN.",
        "final return, PEnGUiN > E2GN2, EGNN and GNN on Racetrack-v0 and Roundabout-v0",
    )
    b.final_return_order(r, HIGHWAY_IDS, ("penguin",), BASELINES)
    return _strict(r)


def _ablation(key: str, other: str, what: str) -> Callable[[_Builder], ClaimResult]:
    def check(b: _Builder) -> ClaimResult:
        r = ClaimResult(
            key,
            f"The learned symmetry score matters: PEnGUiN beats {what}.",
            f"final return, probability that PEnGUiN improves on {model_name(other)} over the 8 MPE conditions "
            "(rliable, stratified-bootstrap 95% interval; supports above 0.5, contradicts below)",
            kind="ablation",
        )
        b.improvement(r, f"P(PEnGUiN > {model_name(other)})", "penguin", other, MPE_CONDITIONS)
        return _strict(r)

    return check


CLAIMS: tuple[Callable[[_Builder], ClaimResult], ...] = (
    _c1,
    _c2,
    _c3,
    _c4,
    _c5,
    _c6,
    _c7,
    _c8,
    _c9,
    _c10,
    _ablation("A1", "blend", "the Blend ablation (both branches at alpha = 0.5, no estimator)"),
    _ablation("A2", "rpp", "the RPP ablation (alpha = 0.5 with Residual Pathway Priors' weight decay)"),
)


def check_claims(metrics: Metrics) -> list[ClaimResult]:
    """Test every claim of the paper and the two ablation checks on ``metrics`` (see the module
    docstring for the rule)."""
    builder = _Builder(metrics)
    return [claim(builder) for claim in CLAIMS]
