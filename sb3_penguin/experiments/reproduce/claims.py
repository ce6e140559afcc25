"""The paper's claims (reference.md section 1), and two ablation checks, as tests on the aggregated results.

**The rule.** Every claim is a family of directional comparisons, each a difference ``d`` of
means across seeds, oriented so that ``d > 0`` is what the paper claims, with its confidence
interval from Welch's t-test at the number of seeds there is
(``scipy.stats.ttest_ind(equal_var=False)``; Welch-Satterthwaite degrees of freedom for the
contrast of four cells in C2; a paired t-test for alpha at the start and the end of the same
runs). The ablation checks A1 and A2 compare PEnGUiN with Blend and RPP by the probability of
improvement over the 8 MPE conditions (rliable, stratified bootstrap), tested against 0.5 by
its bootstrap p-value (twice the smaller share of replicates on either side of 0.5).
**Multiplicity**: the comparisons of one claim that have a test are corrected together with
Holm's step-down procedure at the 5% level: sorted by p-value, the one at step k of m is tested
at 0.05 / (m - k + 1) and counts only if every one before it did (its Holm-adjusted p-value is
then at most 0.05). A comparison that counts *supports* when its interval at its step's level
(coverage 1 - 0.05 / (m - k + 1)) lies above 0 (above 0.5 for a probability of improvement) and
*contradicts* when it lies below; every other comparison with a test is a *tie*, and with fewer
than 2 seeds on either side there is no interval and it is *n/a* (outside the family). For
alpha (C6-C8) a change must also be able to exceed 0.05 (``ALPHA_MIN_EFFECT``): such a
comparison supports only when its interval also reaches above +0.05 and contradicts only when
it also reaches below -0.05, so an interval inside (-0.05, +0.05) shows the change negligible
(a tie): a consistent change of alpha by 0.01 is not what the paper describes. A claim
**supports** when every comparison supports, **contradicts** when any comparison contradicts,
and is **inconclusive** otherwise (ties, n/a or missing runs). "Best or tied" claims support
when no comparison contradicts and, in every condition, at least one supports (so that noise
alone cannot support them). **Rank-based check**: next to every t-test, the same contrast of
medians (of the two groups, of C2's four cells, or of the paired differences) with a stratified
bootstrap interval and p-value (each group, or the pairs, resampled on its own; 2,000
replications from ``numpy.random.RandomState(0)`` afresh), corrected and decided by the same
rule; the claim's verdict is the t-tests', and every comparison whose rank-based verdict differs is marked (a few outlying
seeds move a mean far more than a median; with few seeds a bootstrap interval spans little more
than the range of the values, so there the check is lenient and a disagreement says little).
The probability of improvement is a rank statistic
itself and has no separate check. **Power**: every comparison states the smallest true
difference its t-test detects with 80% power at the 5% level, at the observed spread and n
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
from sb3_penguin.experiments.reproduce.statistics import BootstrapTest, Difference, Test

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


def verdict_of(test: Test, min_effect: float = 0.0, significance: float = statistics.SIGNIFICANCE) -> str:
    """``better``/``worse``/``tie``/``n/a`` of one test oriented as claimed, at one significance level.

    ``better`` when the test rejects (``p <= significance``) and its interval of coverage
    ``1 - significance`` lies above the null and reaches above ``null + min_effect``; ``worse``
    the other way round; else ``tie``.

    :param test: the difference (or probability of improvement) and its intervals.
    :param min_effect: the smallest change that counts: an interval inside
        ``(null - min_effect, null + min_effect)`` is a tie.
    :param significance: the level of the test (Holm's level of its step in a family).
    """
    if not test.available:
        return "n/a"
    if not test.p <= significance:
        return "tie"
    low, high = test.interval(1 - significance)
    if low > test.null and high > test.null + min_effect:
        return "better"
    if high < test.null and low < test.null - min_effect:
        return "worse"
    return "tie"


@dataclass(frozen=True)
class Decision:
    """How Holm's procedure decided one test of a family.

    :param p: the test's own p-value.
    :param adjusted_p: its Holm-adjusted p-value (it counts when this is at most 5%).
    :param step: its place (1-based) in the family sorted by p-value.
    :param family: the number of tests in the family.
    :param confidence: coverage of the interval at its step's level, ``1 - 0.05 / (family - step + 1)``.
    :param low: lower end of that interval.
    :param high: upper end.
    :param verdict: ``better``, ``worse`` or ``tie``.
    """

    p: float
    adjusted_p: float
    step: int
    family: int
    confidence: float
    low: float
    high: float
    verdict: str

    def text(self) -> str:
        """``Holm k/m: adjusted p = ..., 99.17% CI [low, high]``."""
        return (
            f"Holm {self.step}/{self.family}: adjusted p {p_text(self.adjusted_p)}, "
            f"{_percent(self.confidence)} CI [{self.low:+.2f}, {self.high:+.2f}]"
        )

    def as_dict(self) -> dict[str, float | int | str]:
        """Plain data (``claims.json``)."""
        return {
            "p": self.p,
            "adjusted_p": self.adjusted_p,
            "step": self.step,
            "family": self.family,
            "confidence": self.confidence,
            "ci_low": self.low,
            "ci_high": self.high,
            "verdict": self.verdict,
        }


def _percent(confidence: float) -> str:
    return f"{100 * confidence:.4g}%"


def p_text(p: float) -> str:
    """``= p`` in two digits; for 0 (no bootstrap replicate on the null's side), ``<`` the
    smallest p-value the bootstrap resolves."""
    return f"< {2 / statistics.BOOTSTRAP_REPS:.2g}" if p == 0 else f"= {p:.2g}"


def holm_decisions(
    tests: Sequence[Test | None], min_effects: Sequence[float] | None = None
) -> list[Decision | None]:
    """Decide a family of tests with Holm's step-down procedure at :data:`statistics.SIGNIFICANCE`.

    The family is the tests that are :attr:`available` (the others get ``None``); a test counts
    when its Holm-adjusted p-value is at most the level, and its verdict is then
    :func:`verdict_of` at its step's level; every other test of the family is a tie.

    :param tests: the tests, ``None`` for a comparison without one.
    :param min_effects: each test's smallest change that counts (0 for all if not given).
    """
    effects = list(min_effects) if min_effects is not None else [0.0] * len(tests)
    family = [(i, test) for i, test in enumerate(tests) if test is not None and test.available]
    decisions: list[Decision | None] = [None] * len(tests)
    if not family:
        return decisions
    p = [float(test.p) for _, test in family]
    adjusted, steps = statistics.holm(p)
    for j, (i, test) in enumerate(family):
        level = statistics.SIGNIFICANCE / (len(family) - int(steps[j]) + 1)
        low, high = test.interval(1 - level)
        counts = adjusted[j] <= statistics.SIGNIFICANCE
        verdict = verdict_of(test, effects[i], level) if counts else "tie"
        decisions[i] = Decision(
            p[j], float(adjusted[j]), int(steps[j]), len(family), 1 - level, low, high, verdict
        )
    return decisions


@dataclass
class Comparison:
    """One directional comparison: ``left`` vs ``right``, claimed ``left - right > 0``
    (a probability of improvement: claimed above 0.5).

    Its verdicts are set by :func:`decide` with the other comparisons of its claim: ``verdict``
    from the t-test (or the probability of improvement), ``rank_verdict`` from the bootstrap of
    medians (``None`` without one).
    """

    group: str
    label: str
    left: Stat
    right: Stat
    test: Difference | None = None
    rank: BootstrapTest | None = None
    improvement: BootstrapTest | None = None
    min_effect: float = 0.0
    verdict: str = "n/a"
    decision: Decision | None = None
    rank_verdict: str | None = None
    rank_decision: Decision | None = None

    @property
    def primary(self) -> Test | None:
        """The test that gives :attr:`verdict`."""
        return self.improvement if self.improvement is not None else self.test

    @property
    def verdicts_differ(self) -> bool:
        """Whether the rank-based check decides otherwise than the t-test."""
        return self.rank_verdict is not None and self.rank_verdict != self.verdict

    def _decided(self, decision: Decision | None, verdict: str) -> str:
        return f"{decision.text()} -> {verdict}" if decision is not None else f"-> {verdict}"

    def text(self) -> str:
        """One line with the numbers."""
        if self.improvement is not None:
            p = self.improvement
            head = (
                f"{self.label}: P(improvement) = {p.as_interval().text()} (n = {p.n} seeds per condition; 0.5 = no "
                f"difference)"
            )
            if not p.available:
                return f"{head}, fewer than 2 seeds -> {self.verdict}"
            return f"{head}, bootstrap p {p_text(p.p)}; {self._decided(self.decision, self.verdict)}"
        test = self.test
        assert test is not None
        sides = f"{self.left.text()} vs {self.right.text()}" if self.left.n else "(paired)"
        if not test.available:
            return f"{self.label}: {sides}, d = {test.estimate:+.2f}, fewer than 2 seeds -> {self.verdict}"
        line = (
            f"{self.label}: {sides}, d = {test.estimate:+.2f} [95% CI {test.low:+.2f}, {test.high:+.2f}], "
            f"{'paired t' if test.method == 'paired' else 'Welch t'}({test.df:.1f}), p = {test.p:.2g}, "
            f"MDD = {test.mdd:.2f}; {self._decided(self.decision, self.verdict)}"
        )
        rank = self.rank
        if rank is not None and rank.available and self.rank_verdict is not None:
            line += (
                f"; {rank.method} {rank.estimate:+.2f} [95% CI {rank.low:+.2f}, {rank.high:+.2f}], "
                f"bootstrap p {p_text(rank.p)}, {self._decided(self.rank_decision, self.rank_verdict)}"
            )
            if self.verdicts_differ:
                line += f" **(rank-based: {self.rank_verdict})**"
        return line

    def as_dict(self) -> dict[str, Any]:
        """Plain data (``claims.json``)."""
        data: dict[str, Any] = {"group": self.group, "label": self.label, "verdict": self.verdict}
        data["rank_verdict"] = self.rank_verdict
        data["verdicts_differ"] = self.verdicts_differ
        data["min_effect"] = self.min_effect
        data["left"] = {"mean": self.left.mean, "se": self.left.se, "n": self.left.n}
        data["right"] = {"mean": self.right.mean, "se": self.right.se, "n": self.right.n}
        if self.test is not None:
            data["test"] = self.test.as_dict()
        if self.improvement is not None:
            data["probability_of_improvement"] = self.improvement.as_dict()
        if self.decision is not None:
            data["holm"] = self.decision.as_dict()
        if self.rank is not None:
            data["rank_check"] = self.rank.as_dict()
        if self.rank_decision is not None:
            data["rank_holm"] = self.rank_decision.as_dict()
        data["text"] = self.text()
        return data


def decide(comparisons: Sequence[Comparison]) -> None:
    """Set the verdicts of one claim's comparisons: Holm's procedure over the family of their
    t-tests (and probabilities of improvement), and separately over the family of their
    rank-based checks (see the module docstring)."""
    effects = [c.min_effect for c in comparisons]
    for comparison, decision in zip(comparisons, holm_decisions([c.primary for c in comparisons], effects)):
        comparison.decision = decision
        comparison.verdict = decision.verdict if decision is not None else "n/a"
    for comparison, decision in zip(comparisons, holm_decisions([c.rank for c in comparisons], effects)):
        comparison.rank_decision = decision
        if comparison.rank is not None:
            comparison.rank_verdict = decision.verdict if decision is not None else "n/a"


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

    def rank_disagreements(self) -> list[Comparison]:
        """The comparisons whose rank-based verdict differs from their t-test's."""
        return [c for c in self.comparisons if c.verdicts_differ]

    def rank_counts(self) -> str:
        """``k of n differ`` over the comparisons with a rank-based check (``-`` if none)."""
        checked = [c for c in self.comparisons if c.rank_verdict is not None]
        if not checked:
            return "-"
        differ = len(self.rank_disagreements())
        return f"{differ} of {len(checked)} differ" if differ else f"all {len(checked)} agree"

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
            "rank_disagreements": len(self.rank_disagreements()),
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
        x, y = list(a.values()), list(b.values())
        test, rank = statistics.welch(x, y), statistics.median_difference(x, y)
        self._add(result, group, label, Stat.of(x), Stat.of(y), test, rank, min_effect)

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
        x, y = [a[s] for s in seeds], [b[s] for s in seeds]
        test, rank = statistics.paired(x, y), statistics.paired_median(x, y)
        self._add(result, group, label, Stat.of(x), Stat.of(y), test, rank, min_effect)

    def gap_change(
        self, result: ClaimResult, group: str, label: str, model: str, base: str, other: str
    ) -> None:
        # (model - GNN) on the symmetric base minus (model - GNN) on the asymmetric variant.
        cells = [self.values("final_return", c, m) for c in (base, other) for m in (model, "gnn")]
        if any(c is None for c in cells):
            result.missing.append(label)
            return
        values = [list(c.values()) for c in cells if c is not None]
        groups = list(zip(values, (1.0, -1.0, -1.0, 1.0)))
        test, rank = statistics.contrast(groups), statistics.median_contrast(groups)
        stats = [Stat.of(v) for v in values]
        gap_base = Stat(
            stats[0].mean - stats[1].mean, math.hypot(stats[0].se, stats[1].se), min(stats[0].n, stats[1].n)
        )
        gap_other = Stat(
            stats[2].mean - stats[3].mean, math.hypot(stats[2].se, stats[3].se), min(stats[2].n, stats[3].n)
        )
        self._add(result, group, label, gap_base, gap_other, test, rank)

    def improvement(
        self, result: ClaimResult, label: str, model: str, other: str, conditions: tuple[str, ...]
    ) -> None:
        """Probability of improvement of ``model`` over ``other`` in final return over ``conditions``."""
        x, y, used = improvement_matrices(self.metrics, "final_return", model, other, conditions)
        if not used:
            result.missing.append(label)
            return
        left = Stat.of(list(x.mean(axis=1)))
        right = Stat.of(list(y.mean(axis=1)))
        label = f"{label} ({len(used)} of {len(conditions)} conditions)"
        result.comparisons.append(
            Comparison("all", label, left, right, improvement=statistics.improvement_test(x, y))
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
        rank: BootstrapTest,
        min_effect: float = 0.0,
    ) -> None:
        result.comparisons.append(
            Comparison(group, label, left, right, test=test, rank=rank, min_effect=min_effect)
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
    decide(result.comparisons)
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
    decide(result.comparisons)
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
            "(rliable, stratified bootstrap; supports above 0.5, contradicts below)",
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
