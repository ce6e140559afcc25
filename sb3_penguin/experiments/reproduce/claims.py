"""The paper's claims (reference.md section 1) as tests on the aggregated results.

**The rule.** Every claim is a list of directional comparisons, each a difference ``d`` of
means across seeds, oriented so that ``d > 0`` is what the paper claims. Its standard error is
``se = sqrt(se_a^2 + se_b^2)`` for independent runs (the s.e. of the per-seed differences for
paired quantities, e.g. alpha at the start and at the end of the same runs). With ``z = d / se``:
``z > 2`` *supports* the comparison, ``z < -2`` *contradicts* it, anything between is a *tie*,
and with fewer than 2 seeds on either side there is no s.e. and the comparison is *n/a*. For
alpha (C6-C8) a difference must also exceed 0.05 (``ALPHA_MIN_EFFECT``) to count: a paired
s.e. can be tiny, and a consistent change of alpha by 0.01 is not what the paper describes. A claim
**supports** when every comparison supports, **contradicts** when any comparison contradicts,
and is **inconclusive** otherwise (ties, n/a or missing runs). "Best or tied" claims support
when no comparison contradicts and, in every condition, at least one supports (so that noise
alone cannot support them).

``|z| > 2`` is a normal-approximation 95% threshold. With 2 seeds per cell each s.e. has one
degree of freedom and a t-test would need ``|t|`` of about 4 to 12: quick-preset verdicts are
indicative only.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from sb3_penguin.experiments.reproduce.presets import HAND_ALPHA_MODEL, HIGHWAY_IDS, MPE_IDS

Z_THRESHOLD = 2.0
#: Smallest change of alpha (in [0, 1]) that a comparison of alphas counts as a difference.
ALPHA_MIN_EFFECT = 0.05
MODEL_NAMES: dict[str, str] = {
    "penguin": "PEnGUiN",
    "e2gn2": "E2GN2",
    "egnn": "EGNN",
    "gnn": "GNN",
    "mlp": "MLP",
    HAND_ALPHA_MODEL: "PEnGUiN, hand alpha",
    "blend": "Blend (alpha = 0.5)",
    "rpp": "RPP",
}
#: ``metrics[metric][(condition, model)][seed] = value``
Metrics = Mapping[str, Mapping[tuple[str, str], Mapping[int, float]]]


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

    def __sub__(self, other: Stat) -> Stat:
        return Stat(self.mean - other.mean, math.hypot(self.se, other.se), min(self.n, other.n))

    def text(self, digits: int = 2) -> str:
        """``mean ± se`` (``mean (1 seed)`` without an s.e.)."""
        if self.n == 0:
            return "-"
        if self.n < 2 or not np.isfinite(self.se):
            return f"{self.mean:.{digits}f} (1 seed)"
        return f"{self.mean:.{digits}f} ± {self.se:.{digits}f}"


def verdict_of(difference: Stat, min_effect: float = 0.0) -> tuple[str, float]:
    """``better``/``worse``/``tie``/``n/a`` and ``z`` of a difference oriented as claimed.

    :param difference: the difference, positive when the claim holds.
    :param min_effect: differences of at most this size are ties whatever their ``z``.
    """
    if difference.n < 2 or not np.isfinite(difference.se):
        return "n/a", math.nan
    if difference.se == 0:
        z = math.copysign(math.inf, difference.mean) if difference.mean else 0.0
    else:
        z = difference.mean / difference.se
    if abs(difference.mean) <= min_effect:
        return "tie", z
    if z > Z_THRESHOLD:
        return "better", z
    if z < -Z_THRESHOLD:
        return "worse", z
    return "tie", z


@dataclass
class Comparison:
    """One directional comparison: ``left`` vs ``right``, claimed ``left - right > 0``."""

    group: str
    label: str
    left: Stat
    right: Stat
    difference: Stat
    verdict: str
    z: float

    def text(self) -> str:
        """One line with the numbers."""
        z = "n/a" if not np.isfinite(self.z) else f"{self.z:+.1f}"
        return (
            f"{self.label}: {self.left.text()} vs {self.right.text()}, "
            f"d = {self.difference.mean:+.2f}, z = {z} -> {self.verdict}"
        )


@dataclass
class ClaimResult:
    """A claim, how it was tested, its comparisons and its verdict."""

    key: str
    claim: str
    test: str
    verdict: str = "not tested"
    comparisons: list[Comparison] = field(default_factory=list)
    missing: list[str] = field(default_factory=list)

    def counts(self) -> str:
        """``k/n support, j contradict`` (plus missing)."""
        tally = {
            name: sum(c.verdict == name for c in self.comparisons)
            for name in ("better", "worse", "tie", "n/a")
        }
        text = f"{tally['better']}/{len(self.comparisons)} support, {tally['worse']} contradict"
        text += f", {tally['tie']} tie, {tally['n/a']} n/a" if tally["tie"] or tally["n/a"] else ""
        return text + (f", {len(self.missing)} missing" if self.missing else "")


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
        a, b = self.stat(metric, *left), self.stat(metric, *right)
        if a is None or b is None:
            result.missing.append(label)
            return
        self._add(result, group, label, a, b, a - b, min_effect)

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
        diff = Stat.of([a[s] - b[s] for s in seeds])
        left_stat, right_stat = Stat.of([a[s] for s in seeds]), Stat.of([b[s] for s in seeds])
        self._add(result, group, label, left_stat, right_stat, diff, min_effect)

    def gap_change(
        self, result: ClaimResult, group: str, label: str, model: str, base: str, other: str
    ) -> None:
        # (model - GNN) on the symmetric base minus (model - GNN) on the asymmetric variant.
        stats = [self.stat("final_return", c, m) for c in (base, other) for m in (model, "gnn")]
        if any(s is None for s in stats):
            result.missing.append(label)
            return
        gap_base, gap_other = stats[0] - stats[1], stats[2] - stats[3]
        self._add(result, group, label, gap_base, gap_other, gap_base - gap_other)

    @staticmethod
    def _add(
        result: ClaimResult,
        group: str,
        label: str,
        left: Stat,
        right: Stat,
        diff: Stat,
        min_effect: float = 0.0,
    ) -> None:
        verdict, z = verdict_of(diff, min_effect)
        result.comparisons.append(Comparison(group, label, left, right, diff, verdict, z))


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
BASELINES = ("e2gn2", "egnn", "gnn")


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
        "(which the paper calls robust): (model - GNN) on None > (model - GNN) on Bias / Safety, final return",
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


CLAIMS: tuple[Callable[[_Builder], ClaimResult], ...] = (_c1, _c2, _c3, _c4, _c5, _c6, _c7, _c8, _c9, _c10)


def check_claims(metrics: Metrics) -> list[ClaimResult]:
    """Test every claim of the paper on ``metrics`` (see the module docstring for the rule)."""
    builder = _Builder(metrics)
    return [claim(builder) for claim in CLAIMS]
