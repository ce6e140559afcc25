"""``results.md``: the results table, the extras, the claims check and the figures of a results folder."""

from __future__ import annotations

import time
from collections import Counter
from pathlib import Path

import numpy as np

from sb3_penguin.experiments.reproduce import claims as claims_module
from sb3_penguin.experiments.reproduce.aggregation import SAFETY_CONDITION, Results, sweep_points
from sb3_penguin.experiments.reproduce.claims import Stat, model_name
from sb3_penguin.experiments.reproduce.plots import LAYOUT, MODEL_ORDER
from sb3_penguin.experiments.reproduce.presets import HAND_ALPHA_MODEL

FIGURE_TEXT = {
    "learning_curves.png": "learning curves, one panel per condition, mean ± s.e. across seeds (dotted: random actions)",
    "alpha_training.png": "PEnGUiN's alpha over training on Tag, TagSafety, TagDecoy: mean, min, max, averaged over seeds",
    "alpha_heatmap.png": "trained Equivariance Estimator's alpha for an agent node over (x, y) on TagSafety",
    "hand_alpha.png": "hand-designed against learned alpha on TagSafety: return and alpha over training",
    "asymmetry_sweep.png": "SpreadBias-v0 with bias 0, 0.1, 0.3, 0.6: final return and PEnGUiN's alpha",
}


def _ordered_conditions(conditions: set[str]) -> list[str]:
    known = [c for row in LAYOUT for c in row if c in conditions]
    return known + sorted(conditions - set(known))


def _ordered_models(models: set[str]) -> list[str]:
    return [m for m in MODEL_ORDER if m in models] + sorted(models - set(MODEL_ORDER))


def _bold_best(texts: dict[str, str], stats: dict[str, Stat]) -> dict[str, str]:
    valid = {m: s.mean for m, s in stats.items() if s.n > 0}
    if not valid:
        return texts
    best = max(valid, key=valid.get)
    return {m: (f"**{t}**" if m == best else t) for m, t in texts.items()}


def _fmt_error(stat: Stat) -> str:
    if stat.n == 0:
        return "-"
    return f"{stat.mean:.1e}" if stat.n < 2 else f"{stat.mean:.1e} ± {stat.se:.0e}"


def main_table(results: Results) -> list[str]:
    """Per condition and model: seeds, final return, AUC, equivariance error, final mean alpha."""
    cells = results.cells()
    lines = [
        "| condition | model | seeds | final return | AUC | equivariance error (relative) | final mean alpha |",
        "|---|---|---|---|---|---|---|",
    ]
    for condition in _ordered_conditions({c for c, _ in cells}):
        models = _ordered_models({m for c, m in cells if c == condition})
        finals = {m: results.stat("final_return", condition, m) for m in models}
        aucs = {m: results.stat("auc", condition, m) for m in models}
        final_text = _bold_best({m: s.text() for m, s in finals.items()}, finals)
        auc_text = _bold_best({m: s.text() for m, s in aucs.items()}, aucs)
        for model in models:
            error = results.stat("equivariance_error", condition, model)
            relative = results.stat("relative_equivariance_error", condition, model)
            alpha = results.stat("alpha_final_mean", condition, model)
            error_text = "-" if error.n == 0 else f"{_fmt_error(error)} ({relative.mean:.1e})"
            lines.append(
                f"| {condition} | {model_name(model)} | {len(cells[(condition, model)])} | {final_text[model]} | "
                f"{auc_text[model]} | {error_text} | {alpha.text() if alpha.n else '-'} |"
            )
        if condition in results.random:
            lines.append(
                f"| {condition} | random actions | - | {results.random[condition]:.2f} | - | - | - |"
            )
    return lines


def wide_table(results: Results) -> list[str]:
    """Final return (mean ± s.e.): conditions x models, best in bold (for the README)."""
    cells = results.cells()
    models = [m for m in _ordered_models({m for _, m in cells}) if m != HAND_ALPHA_MODEL]
    conditions = [c for c in _ordered_conditions({c for c, _ in cells}) if "_bias" not in c]
    lines = [
        "| condition | " + " | ".join(model_name(m) for m in models) + " |",
        "|---" * (len(models) + 1) + "|",
    ]
    for condition in conditions:
        stats = {m: results.stat("final_return", condition, m) for m in models}
        texts = _bold_best({m: s.text() for m, s in stats.items()}, stats)
        lines.append(f"| {condition} | " + " | ".join(texts[m] for m in models) + " |")
    return lines


def _power_section(results: Results) -> list[str]:
    seeds = Counter(len(records) for records in results.cells().values())
    steps = sorted({r.agent_steps for r in results.records})
    ses = [
        results.stat("final_return", c, m).se
        for c, m in results.cells()
        if np.isfinite(results.stat("final_return", c, m).se)
    ]
    lines = [
        "## Budget and statistical power",
        "",
        f"- Runs: {len(results.records)} finished; seeds per cell: "
        + ", ".join(f"{n} ({count} cells)" for n, count in sorted(seeds.items()))
        + f"; agent-steps per run: {', '.join(f'{s:,}' for s in steps)}.",
    ]
    if ses:
        median = float(np.median(ses))
        lines.append(
            f"- Median standard error of a cell's final return: {median:.2f}; so the 2-s.e. rule below "
            f"resolves differences of about 2·√2·{median:.2f} = {2 * np.sqrt(2) * median:.2f} and larger between two cells."
        )
    if max(seeds, default=0) < 2:
        lines.append(
            "- **One seed per cell: there is no standard error.** Every comparison is n/a and every claim is "
            "inconclusive; the numbers are single runs."
        )
    elif min(seeds) < 5:
        lines.append(
            f"- With {min(seeds)} seed(s) per cell each standard error rests on {min(seeds) - 1} degree(s) of freedom: "
            "it is itself very noisy, and |z| > 2 is far more lenient than a t-test at this n (|t| > 12.7 at 1 "
            "d.o.f.). Treat every verdict below as indicative, not as a replication."
        )
    lines.append(
        "- The paper trained 10 seeds for an unstated budget (its learning curves have no numeric tables); "
        "`PRESET=paper` is 10 seeds x 2M agent-steps per MPE run."
    )
    return lines


def _provenance(results: Results) -> list[str]:
    commits = Counter(
        str(r.config.get("versions", {}).get("git_commit", "unknown"))[:10] for r in results.records
    )
    first = results.records[0].config.get("versions", {}) if results.records else {}
    versions = ", ".join(f"{k} {v}" for k, v in first.items() if k not in ("git_commit", "platform"))
    return [
        f"- Git commits of the runs: {', '.join(f'`{c}` ({n} runs)' for c, n in commits.most_common())}.",
        f"- Versions (first run): {versions}; platform: {first.get('platform', 'unknown')}.",
        "- Every run folder (`runs/<condition>/<model>/<seed>/`) holds its `config.yml` (resolved hyperparameters, "
        "seed, versions, git commit) and `cell.yml` (the grid cell).",
    ]


def _hand_alpha_section(results: Results) -> list[str]:

    if (SAFETY_CONDITION, HAND_ALPHA_MODEL) not in results.cells():
        return []
    lines = [
        "## Hand-designed alpha (TagSafety-v0)",
        "",
        "alpha = 0 where x > 0 and y > 0, 1 elsewhere (`penguin_envs.mpe.asymmetries.safety_region_score`), against the "
        "learned Equivariance Estimator.",
        "",
        "| model | seeds | final return | AUC |",
        "|---|---|---|---|",
    ]
    for model in (HAND_ALPHA_MODEL, "penguin"):
        final = results.stat("final_return", SAFETY_CONDITION, model)
        auc = results.stat("auc", SAFETY_CONDITION, model)
        lines.append(f"| {model_name(model)} | {final.n} | {final.text()} | {auc.text()} |")
    return lines + [""]


def _sweep_section(results: Results) -> list[str]:

    points = sweep_points(results.records)
    if len(points) < 2:
        return []
    lines = [
        "## Asymmetry sweep (SpreadBias-v0, landmarks observed at + (bias, 0))",
        "",
        "| bias | condition | PEnGUiN final return | E2GN2 final return | PEnGUiN final mean alpha |",
        "|---|---|---|---|---|",
    ]
    for bias, condition in points.items():
        cells = [results.stat("final_return", condition, m).text() for m in ("penguin", "e2gn2")]
        alpha = results.stat("alpha_final_mean", condition, "penguin")
        lines.append(f"| {bias:g} | {condition} | {cells[0]} | {cells[1]} | {alpha.text(3)} |")
    return lines + [""]


def _claims_section(results: Results) -> list[str]:
    rule = (claims_module.__doc__ or "").split("**The rule.**", 1)[-1].strip()
    lines = ["## Claims check", "", "**Rule.** " + " ".join(rule.split()), ""]
    lines += ["| claim | verdict | comparisons |", "|---|---|---|"]
    for claim in results.claims:
        lines.append(f"| {claim.key}: {claim.claim} | **{claim.verdict}** | {claim.counts()} |")
    lines.append("")
    for claim in results.claims:
        lines.append(f"**{claim.key}** ({claim.verdict}): {claim.claim} Test: {claim.test}.")
        lines.append("")
        lines += [f"- {comparison.text()}" for comparison in claim.comparisons]
        if claim.missing:
            lines.append(f"- missing runs for: {'; '.join(claim.missing)}")
        lines.append("")
    return lines


def write_report(
    results: Results,
    figures: dict[str, Path | None],
    preset_name: str | None = None,
    command: str | None = None,
) -> Path:
    """Write ``<out>/results.md``."""
    out = results.out
    plan_path = out / "plan.yml"
    planned = None
    if plan_path.is_file():
        import yaml

        planned = len(yaml.safe_load(plan_path.read_text()) or [])
    title = f"# Reproduction results: {preset_name or out.name}"
    lines = [
        title,
        "",
        f"Made by `{command or f'make reproduce PRESET={preset_name or out.name}'}` on {time.strftime('%Y-%m-%d %H:%M')}"
        + (f"; {len(results.records)} of {planned} planned runs are finished." if planned else "."),
        "",
        *_provenance(results),
        "",
        *_power_section(results),
        "",
        "## Results",
        "",
        "Return = per-agent episode return (higher is better). **Final return**: mean over the episodes of the last "
        "10% of agent-steps; **AUC**: mean of the 20-bin learning curve (area under it / budget); both mean ± s.e. "
        "across seeds, best of each condition in bold (bold is the highest mean, not a significance test). "
        "**Equivariance error**: max over the trained policy's own observations (one 25-step episode, 2 copies) and "
        "8 random O(2) elements of |mean(g·obs) − g·mean(obs)|, mean over seeds; in brackets relative to the mean "
        "norm of the action mean. Exactly equivariant models (E2GN2, EGNN) sit at float32 round-off.",
        "",
        "### Final return, conditions x models",
        "",
        *wide_table(results),
        "",
        "### Every cell",
        "",
        *main_table(results),
        "",
        *_hand_alpha_section(results),
        *_sweep_section(results),
        *_claims_section(results),
        "## Figures",
        "",
    ]
    for name, path in figures.items():
        if path is None:
            lines.append(f"- `{name}`: not made (this results folder has no runs for it)")
        else:
            lines += [f"- `{name}`: {FIGURE_TEXT.get(name, '')}", "", f"![{name}]({name})", ""]
    lines += [
        "",
        "## Files",
        "",
        "`curves.csv` (condition, env, model, policy, seed, step, return: the binned curves), `alpha.csv` "
        "(alpha mean/min/max per rollout), `runs.csv` (one row per run), `summary.csv` (mean and s.e. per cell), "
        "`alpha_heatmap.csv` (seed, x, y, alpha), `claims.json`, `plan.yml` (the "
        "grid), `grid.log` (what the runner did).",
        "",
    ]
    path = out / "results.md"
    path.write_text("\n".join(lines))
    return path
