"""``results.md``: provenance, power, the results tables, the rliable statistics, the alpha
diagnostics, the claims check and the figures of a results folder."""

from __future__ import annotations

import math
import time
from collections import Counter
from pathlib import Path

import numpy as np
from scipy import stats as scipy_stats

from sb3_penguin.callbacks import ALPHA_SHARES, HIGH_ALPHA, LOW_ALPHA
from sb3_penguin.experiments.provenance import REPOSITORY
from sb3_penguin.experiments.reproduce import claims as claims_module
from sb3_penguin.experiments.reproduce import statistics
from sb3_penguin.experiments.reproduce.aggregation import (
    DIVERGED_RATIO,
    JUMP_KL,
    REFERENCE_MODEL,
    RETURN_SCALE_FLOOR,
    SAFETY_CONDITION,
    STALLED_KL,
    Results,
    collapsed,
    collect,
    provenance,
    sweep_points,
    value_network_diverged,
)
from sb3_penguin.experiments.reproduce.claims import ALPHA_MIN_EFFECT, ClaimResult, Stat, model_name
from sb3_penguin.experiments.reproduce.plots import LAYOUT, MODEL_ORDER
from sb3_penguin.experiments.reproduce.presets import (
    HAND_ALPHA_MODEL,
    MPE_IDS,
    PARALLEL_EFFICIENCY,
    PRESETS,
    Preset,
    Run,
    estimate_minutes,
    stored_spec,
)
from sb3_penguin.experiments.reproduce.records import RECORDS_FILE
from sb3_penguin.experiments.reproduce.runner import MODEL_RECORD
from sb3_penguin.experiments.reproduce.statistics import Descriptive, Interval
from sb3_penguin.registry import NETWORK_MODELS

FIGURE_TEXT = {
    "learning_curves.png": "learning curves, one panel per condition: mean across seeds with its 95% bootstrap "
    "interval (dotted: random actions)",
    "aggregate_iqm.png": "IQM of the normalised final return and AUC over the conditions of each suite, with 95% "
    "stratified-bootstrap intervals",
    "performance_profile.png": "performance profiles: the fraction of runs whose normalised final return exceeds "
    "tau, with 95% intervals",
    "probability_of_improvement.png": "probability that PEnGUiN's final return exceeds each other model's, with "
    "95% intervals (0.5: no difference)",
    "alpha_training.png": "PEnGUiN's alpha over training on every condition: mean over seeds of the rollout's mean, "
    "min and max alpha (band: 95% bootstrap interval of the mean)",
    "alpha_heatmap.png": "trained Equivariance Estimator's alpha for an agent node over (x, y) on TagSafety, every seed",
    "decoy_alpha.png": "PEnGUiN's alpha on the decoy nodes against the real-objective nodes, per seed",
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
    best = max(valid, key=valid.__getitem__)
    return {m: (f"**{t}**" if m == best else t) for m, t in texts.items()}


def _fmt_error(stat: Stat) -> str:
    if stat.n == 0:
        return "-"
    return f"{stat.mean:.1e}" if stat.n < 2 else f"{stat.mean:.1e} ± {stat.se:.0e}"


def _interval(interval: Interval | None, digits: int = 2) -> str:
    return "-" if interval is None else interval.text(digits)


def _median_share(scores: Descriptive | None) -> str:
    # Beside a "mean ± s.e." column: the median and the share of seeds below random actions.
    return "-" if scores is None else f"{scores.median:.2f} / {scores.share_text()}"


def _median(scores: Descriptive | None) -> str:
    return "-" if scores is None else f"{scores.median:.2f}"


def _scores(scores: Descriptive | None, share: bool = True) -> str:
    return "-" if scores is None else scores.text(share=share)


def main_table(results: Results) -> list[str]:
    """Per condition and model: seeds, final return (mean ± s.e., IQM [95% CI], median and share of
    seeds below random actions), AUC (mean ± s.e., IQM [95% CI], median), equivariance error, final
    mean alpha."""
    cells = results.cells()
    lines = [
        "| condition | model | seeds | final return | final return IQM [95% CI] | median / below random | AUC | "
        "AUC IQM [95% CI] | AUC median | equivariance error (relative) | final mean alpha |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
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
            final_iqm = results.summary.cells.get("final_return", {}).get((condition, model))
            auc_iqm = results.summary.cells.get("auc", {}).get((condition, model))
            final_scores = results.summary.cell_scores.get("final_return", {}).get((condition, model))
            auc_scores = results.summary.cell_scores.get("auc", {}).get((condition, model))
            lines.append(
                f"| {condition} | {model_name(model)} | {len(cells[(condition, model)])} | {final_text[model]} | "
                f"{_interval(final_iqm)} | {_median_share(final_scores)} | {auc_text[model]} | "
                f"{_interval(auc_iqm)} | {_median(auc_scores)} | {error_text} | {alpha.text() if alpha.n else '-'} |"
            )
        if condition in results.random:
            lines.append(
                f"| {condition} | random actions | - | {results.random[condition]:.2f} | - | - | - | - | - | - | - |"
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


def _runs(n: int) -> str:
    return f"{n} run" if n == 1 else f"{n} runs"


def _health_section(results: Results) -> list[str]:
    """Per cell: how many runs' value networks diverged, and the share of stalled updates."""
    cells = {key: records for key, records in results.cells().items() if any(r.health for r in records)}
    if not cells:
        return []
    models = _ordered_models({m for _, m in cells})
    conditions = _ordered_conditions({c for c, _ in cells})
    lines = [
        "## Training health",
        "",
        "Each cell: the runs whose value network diverged out of its runs, how many of them were still that far "
        "off at the last update, and in brackets the mean share of updates after which the policy had not moved "
        f"(`train/approx_kl` < {STALLED_KL:g}: where the policy and value gradients are clipped together, a "
        "finite `max_grad_norm`, a diverged value network's gradient takes the whole clipped norm). A value "
        f"network diverged when an update's PPO value loss was more than {DIVERGED_RATIO:g} times the mean "
        "squared return of the episodes that ended in the rollout it trained on (taken as at least "
        f"{RETURN_SCALE_FLOOR:g}): the RMS error of its values more than {math.sqrt(DIVERGED_RATIO):g} times "
        "the RMS return, values that no episode reaches (a fresh value network predicts about 0: a ratio of "
        "about 1 or below). From each run's `progress.csv` and `monitor.csv`.",
        "",
        "| condition | " + " | ".join(model_name(m) for m in models) + " |",
        "|---" * (len(models) + 1) + "|",
    ]
    diverged_at_end = stalled_runs = 0
    by_model = {model: [0, 0, 0] for model in models}  # diverged runs, runs with a far move, runs
    for condition in conditions:
        row = []
        for model in models:
            records = [r for r in cells.get((condition, model), []) if r.health]
            if not records:
                row.append("-")
                continue
            diverged = sum(value_network_diverged(r.health) for r in records)
            at_end = sum(value_network_diverged(r.health, at_end=True) for r in records)
            stalled = float(np.mean([r.health["stalled_fraction"] for r in records]))
            diverged_at_end += at_end
            by_model[model][0] += diverged
            by_model[model][1] += sum(r.health["jumps"] > 0 for r in records)
            by_model[model][2] += len(records)
            stalled_runs += sum(r.health["stalled_fraction"] > 0.1 for r in records)
            row.append(f"{diverged}/{len(records)}, {at_end} at the end ({100 * stalled:.0f}%)")
        lines.append(f"| {condition} | " + " | ".join(row) + " |")
    healthy = [r for records in cells.values() for r in records if r.health]
    jumps = sum(r.health["jumps"] for r in healthy)
    updates = sum(r.health["updates"] for r in healthy)
    diverged_runs = sum(d for d, _, _ in by_model.values())
    jumped = sum(j for _, j, _ in by_model.values())
    lines += [
        "",
        "Diverged value networks by model, over every condition: "
        + ", ".join(f"{model_name(m)} {d}/{n}" for m, (d, _, n) in by_model.items())
        + ".",
        "",
        f"Runs with at least one update that moved the policy far (`train/approx_kl` > {JUMP_KL:g}), by model: "
        + ", ".join(f"{model_name(m)} {j}/{n}" for m, (_, j, n) in by_model.items())
        + ".",
        "",
        f"{diverged_runs} of {len(healthy)} runs had a diverged value network, {diverged_at_end} of them still at the "
        f"last update; in {stalled_runs} the policy stalled "
        f"after more than 10% of the updates. {jumps} of {updates} updates moved the policy far "
        f"(`train/approx_kl` > {JUMP_KL:g}), in {_runs(jumped)}.",
        "",
    ]
    return lines


def _preset(results: Results, preset_name: str | None) -> Preset | None:
    """The preset a report is written for (named, else the results folder's name), if it is one."""
    return PRESETS.get(preset_name or results.out.name)


def _time_section(results: Results, preset_name: str | None = None) -> list[str]:
    """Measured training speed of every cell against the planning speed that sized the grid, on
    the workers and CPU the runs recorded."""
    timed = [
        (r, Run.from_spec(r.cell)) for r in results.records if r.cell and r.health.get("training_seconds")
    ]
    if not timed:
        return []
    preset = _preset(results, preset_name)
    speeds = preset.planning()[0] if preset is not None else None
    recorded = Counter(r.cell["workers"] for r, _ in timed if "workers" in r.cell)
    if recorded:
        workers = recorded.most_common(1)[0][0]
        on = f"{workers} workers (as {sum(recorded.values())} of the {len(timed)} runs recorded)"
    else:
        workers = preset.cap_workers if preset is not None else 2
        on = f"{workers} workers (the preset's; the runs did not record theirs)"
    models = _ordered_models({r.model for r, _ in timed})
    conditions = _ordered_conditions({r.condition for r, _ in timed})
    speeds_of: dict[tuple[str, str], list[float]] = {}
    planned: dict[tuple[str, str], float] = {}
    for record, run in timed:
        key = (record.condition, record.model)
        speeds_of.setdefault(key, []).append(record.agent_steps / record.health["training_seconds"])
        planned[key] = speeds.speed(run) if speeds is not None and run.cpus == 1 else run.throughput()
    if speeds is not None:
        basis = (
            f"the planning speeds measured for the preset with {speeds.workers} runs at a time on {speeds.cpu} "
            f"(`{Path(speeds.source).name}`; highway runs: `presets.HIGHWAY_THROUGHPUT`, with the machine to themselves)"
        )
    else:
        basis = (
            "`presets.THROUGHPUT` and `presets.HIGHWAY_THROUGHPUT` (one process on an otherwise idle machine; a "
            f"one-CPU run on {workers} workers is planned at {PARALLEL_EFFICIENCY:.0%} of it)"
        )
    cpus = Counter(str(r.config.get("cpu") or "not recorded") for r, _ in timed)
    lines = [
        "## Training time",
        "",
        "Each cell: the median over its runs of the agent-steps per second it trained at (agent-steps / SB3's last "
        "`time/time_elapsed`, start-up excluded), and in brackets that speed over its planning speed at the "
        f"aggregation: {basis}. The runs trained on "
        + ", ".join(f"{cpu} ({n} runs)" for cpu, n in cpus.most_common())
        + ".",
        "",
        "| condition | " + " | ".join(model_name(m) for m in models) + " |",
        "|---" * (len(models) + 1) + "|",
    ]
    for condition in conditions:
        row = []
        for model in models:
            values = speeds_of.get((condition, model))
            if not values:
                row.append("-")
                continue
            median = float(np.median(values))
            row.append(f"{median:,.0f} ({median / planned[(condition, model)]:.2f})")
        lines.append(f"| {condition} | " + " | ".join(row) + " |")
    worker_seconds = sum(r.health["training_seconds"] * run.cpus for r, run in timed)
    estimate = estimate_minutes([run for _, run in timed], workers, speeds) / 60
    lines += [
        "",
        f"The {len(timed)} runs trained for {worker_seconds / 3600:.1f} worker-hours ({worker_seconds / 3600 / workers:.1f} h "
        f"on {on}, without start-up and idle workers); the estimate for them at those planning speeds was {estimate:.1f} h "
        f"on {workers} workers ({worker_seconds / 3600 / workers / estimate:.2f} times as long).",
        "",
    ]
    return lines


def _return_comparisons(results: Results) -> list[ClaimResult]:
    # The claims whose comparisons are final returns of two cells (their MDDs are in return units).
    return [c for c in results.claims if c.key in ("C1", "C3", "C4", "C5", "C10")]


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
        "- Verdicts: the confidence interval of each difference from Welch's t-test at the seeds there are (a "
        "paired t-test for alpha at the start and the end of the same runs), with the comparisons of each claim "
        f"corrected together by Holm's step-down procedure at the {statistics.SIGNIFICANCE:.0%} level, and a "
        "stratified-bootstrap interval of the same contrast of medians as a rank-based check; see the rule under "
        "the claims check.",
        f"- Descriptive statistics (rliable): IQM with {statistics.CONFIDENCE:.0%} stratified-bootstrap intervals "
        f"(percentile, {statistics.BOOTSTRAP_REPS:,} replications, `numpy.random.RandomState({statistics.BOOTSTRAP_SEED})` "
        "for every estimate: rerunning the aggregation on the same returns reproduces every interval).",
    ]
    if ses:
        median = float(np.median(ses))
        lines.append(f"- Median standard error of a cell's final return: {median:.2f}.")
    mdds = [
        c.test.mdd
        for claim in _return_comparisons(results)
        for c in claim.comparisons
        if c.test is not None and np.isfinite(c.test.mdd)
    ]
    if mdds:
        lines.append(
            f"- **Power**: the final-return comparisons of two cells (C1, C3-C5, C10) detect, with {statistics.POWER:.0%} "
            f"power at the {statistics.SIGNIFICANCE:.0%} level, true differences of {float(np.median(mdds)):.2f} "
            f"return (median over {len(mdds)} comparisons; range {min(mdds):.2f} to {max(mdds):.2f}) at the observed "
            "spread and seeds. A smaller true difference is likely to come out a tie. Every comparison below states "
            "its own (MDD)."
        )
    if max(seeds, default=0) < 2:
        lines.append(
            "- **One seed per cell: there are no intervals.** Every comparison is n/a and every claim is "
            "inconclusive; the numbers are single runs."
        )
    elif min(seeds) < statistics.FEW_SEEDS:
        n = min(seeds)
        critical = float(scipy_stats.t.ppf(1 - statistics.SIGNIFICANCE / 2, 2 * (n - 1)))
        where = (
            "per cell"
            if len(seeds) == 1
            else f"in {seeds[n]} of {sum(seeds.values())} cells (the others have up to {max(seeds)})"
        )
        lines.append(
            f"- **The intervals are wide.** With {n} seed(s) {where} a two-sample Welch test has at most "
            f"{2 * (n - 1)} degree(s) of freedom (t critical value {critical:.1f}, and as low as 1 degree of freedom "
            "when one cell's spread dominates: 12.7), and a bootstrap interval of "
            f"{n} values spans little more than their range. Few comparisons can be decided at this n; a tie here is "
            "not evidence of no difference."
        )
    lines.append(
        "- The paper trained 10 seeds for an unstated budget (its learning curves have no numeric tables); "
        "`PRESET=paper` is 10 seeds x 2M agent-steps per MPE run."
    )
    return lines


def _provenance(results: Results) -> list[str]:
    data = provenance(results)
    commits = ", ".join(f"`{c[:10]}` ({_runs(n)})" for c, n in data["git_commits"].items())
    locks = data["lock_sha256"]
    lock_text = ", ".join(
        ("not recorded" if h in ("None", "") else f"`{h[:12]}`") + f" ({_runs(n)})" for h, n in locks.items()
    )
    first = results.records[0].config.get("versions", {}) if results.records else {}
    skipped = ("git_commit", "platform", "lock_sha256", "differs_from_lock", "lock_note")
    versions = ", ".join(f"{k} {v}" for k, v in first.items() if k not in skipped)
    several = [name for name, values in data["versions"].items() if len(values) > 1 and name != "platform"]
    lines = [
        f"- Git commits of the runs: {commits or 'none'}; runs from a tree with uncommitted changes: "
        f"{data['git_dirty_runs']}.",
        f"- Lock (`requirements/lock.txt`) SHA-256 of the runs: {lock_text or 'none'}"
        + (
            f"; packages that differed from the lock: {', '.join(data['packages_differing_from_lock'])}."
            if data["packages_differing_from_lock"]
            else "."
        ),
        f"- Versions (first run): {versions}; platform: {first.get('platform', 'unknown')}"
        + (f"; differing between runs: {', '.join(several)} (see `provenance.json`)." if several else "."),
        "- CPUs of the runs: "
        + ", ".join(f"{cpu} ({_runs(n)})" for cpu, n in data["cpu_models"].items())
        + "; runs at a time in the grid: "
        + ", ".join(f"{workers} ({_runs(n)})" for workers, n in data["workers"].items())
        + ".",
        f"- Aggregated at commit `{str(data['aggregated_by']['git_commit'])[:10]}`"
        + (" (with uncommitted changes)" if data["aggregated_by"].get("git_dirty") else "")
        + f" with rliable {data['aggregated_by'].get('rliable')}.",
        "- `records.jsonl.gz` holds one record per run: its `config.yml` (resolved hyperparameters, seed, "
        "versions, git commit, lock hash) and `cell.yml` (the grid cell), and what the tables read from its "
        "`monitor.csv`, `progress.csv` and model (curve, returns, alpha, training health, diagnostics, the "
        "model's SHA-256); `provenance.json` sums them up.",
    ]
    here = [r for r in results.records if r.path.is_dir()]
    if len(here) < len(results.records):
        lines.append(
            f"- Run folders: {len(here)} of {len(results.records)} runs have theirs "
            "(`runs/<condition>/<model>/<seed>/`: raw logs and model) in this folder; the others are read from "
            "`records.jsonl.gz` alone (`--compact` keeps their folders under `logs/raw/` on the machine that ran it)."
        )
    if here:
        kept = sum(r.model_kept for r in here)
        removed = sum(r.model_file == MODEL_RECORD for r in here)
        text = f"- Model files: {kept} of the {len(here)} run folders here keep `model.zip`"
        if removed:
            text += (
                f"; {removed} runs' models were removed after their diagnostics were computed, which their "
                f"`{MODEL_RECORD}` keeps with the model's SHA-256"
            )
        lines.append(text + ".")
    return lines


def _aggregate_section(results: Results) -> list[str]:
    summary = results.summary
    if not summary.suites:
        return []
    lines = [
        "## Aggregate statistics (rliable)",
        "",
        "Returns are normalised per condition as (return - low) / (high - low): **high** is the best cell's mean "
        "final return in that condition (any model), **low** the return of random actions (the worst cell's mean "
        "where no random-action return is below the best), so 0 is random and 1 the best model's mean; AUC uses the "
        "same two numbers. The IQM (interquartile mean of all runs x conditions) of each model over a suite's "
        "conditions, with its 95% stratified-bootstrap interval, and beside it the mean and the median of the same "
        "runs x conditions and, of the final return, the share of them below 0. The IQM leaves out the lowest "
        "quarter of the scores, so runs that collapsed barely move it: they show in the mean and in that share. "
        + _zero_text(results),
        "",
        "| suite | model | seeds | final return (normalised IQM) | mean / median / below 0 | AUC (normalised IQM) | "
        "AUC mean / median |",
        "|---|---|---|---|---|---|---|",
    ]
    for suite, conditions in summary.suites.items():
        for model in _ordered_models({m for s, m in summary.aggregate.get("final_return", {}) if s == suite}):
            final = summary.aggregate["final_return"].get((suite, model))
            auc = summary.aggregate.get("auc", {}).get((suite, model))
            final_scores = summary.aggregate_scores.get("final_return", {}).get((suite, model))
            auc_scores = summary.aggregate_scores.get("auc", {}).get((suite, model))
            lines.append(
                f"| {suite} ({len(conditions)} condition{'' if len(conditions) == 1 else 's'}) | {model_name(model)} | {final.n if final else '-'} | "
                f"{_interval(final)} | {_scores(final_scores)} | {_interval(auc)} | "
                f"{_scores(auc_scores, share=False)} |"
            )
    lines += _headline(results)
    lines += ["", "Normalisation of each condition (final return):", ""]
    lines += ["| condition | low | from | high |", "|---|---|---|---|"]
    for condition in _ordered_conditions(set(summary.normalisers)):
        n = summary.normalisers[condition]
        lines.append(f"| {condition} | {n['low']:.2f} | {n['low_is']} | {n['high']:.2f} |")
    lines.append("")
    lines += _improvement_table(results)
    if summary.notes:
        lines += ["", *[f"- {note}" for note in summary.notes]]
    return lines + [""]


def _worst_cell_lows(results: Results, conditions: list[str]) -> list[str]:
    # The conditions whose normalised 0 is the worst cell's mean, not random actions.
    return [c for c in conditions if results.summary.normalisers[c]["low_is"] != "random actions"]


def _zero_text(results: Results) -> str:
    """What a normalised score of 0 is in the conditions of the aggregates."""
    worst = _worst_cell_lows(results, [c for members in results.summary.suites.values() for c in members])
    if not worst:
        return (
            "0 is random actions in every condition of the aggregates, so that share is of runs below random."
        )
    return (
        f"0 is random actions except in {', '.join(worst)}, whose low is the worst cell's mean (no random-action "
        "return below the best cell): there the share counts the runs below that mean."
    )


def _headline(results: Results) -> list[str]:
    """The reference model's aggregate final return in words: IQM, mean, median, share below 0."""
    summary = results.summary
    lines = []
    for suite, conditions in summary.suites.items():
        interval = summary.aggregate.get("final_return", {}).get((suite, REFERENCE_MODEL))
        scores = summary.aggregate_scores.get("final_return", {}).get((suite, REFERENCE_MODEL))
        if interval is None or scores is None:
            continue
        worst = _worst_cell_lows(results, conditions)
        zero = "random actions" + (f"; in {', '.join(worst)} the worst cell's mean" if worst else "")
        lines += [
            "",
            f"**{model_name(REFERENCE_MODEL)} over {suite}**: normalised final return IQM {interval.text()}, mean "
            f"{scores.mean:.2f}, median {scores.median:.2f}; {scores.share_text()} of its runs x conditions score "
            f"below 0 ({zero}).",
        ]
    return lines


def _improvement_table(results: Results) -> list[str]:
    summary = results.summary
    if not summary.improvement:
        return []
    others = _ordered_models({m for _, m in summary.improvement})
    places = [s for s in summary.suites if any((s, m) in summary.improvement for m in others)]
    places += _ordered_conditions({w for w, _ in summary.improvement if w not in summary.suites})
    lines = [
        f"Probability of improvement of {model_name(REFERENCE_MODEL)} over each model (final return; "
        "rliable, 95% stratified-bootstrap interval; 0.5 is no difference, above 0.5 favours "
        f"{model_name(REFERENCE_MODEL)}). Per condition it rests on that condition's seeds alone:",
        "",
        "| over | " + " | ".join(places) + " |",
        "|---" * (len(places) + 1) + "|",
    ]
    for other in others:
        row = [_interval(summary.improvement.get((where, other))) for where in places]
        lines.append(f"| {model_name(other)} | " + " | ".join(row) + " |")
    return lines


def _hand_alpha_section(results: Results) -> list[str]:
    if (SAFETY_CONDITION, HAND_ALPHA_MODEL) not in results.cells():
        return []
    lines = [
        "## Hand-designed alpha (TagSafety-v0)",
        "",
        "alpha = 0 where x > 0 and y > 0, 1 elsewhere (`penguin_envs.mpe.asymmetries.safety_region_score`), against the "
        "learned Equivariance Estimator.",
        "",
        "| model | seeds | final return | below random | AUC | AUC IQM [95% CI] | AUC median |",
        "|---|---|---|---|---|---|---|",
    ]
    for model in (HAND_ALPHA_MODEL, "penguin"):
        final = results.stat("final_return", SAFETY_CONDITION, model)
        auc = results.stat("auc", SAFETY_CONDITION, model)
        auc_iqm = results.summary.cells.get("auc", {}).get((SAFETY_CONDITION, model))
        final_scores = results.summary.cell_scores.get("final_return", {}).get((SAFETY_CONDITION, model))
        auc_scores = results.summary.cell_scores.get("auc", {}).get((SAFETY_CONDITION, model))
        below = "-" if final_scores is None else final_scores.share_text()
        lines.append(
            f"| {model_name(model)} | {final.n} | {final.text()} | {below} | {auc.text()} | {_interval(auc_iqm)} | "
            f"{_median(auc_scores)} |"
        )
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


def _alpha_section(results: Results) -> list[str]:
    cells = results.cells()
    conditions = _ordered_conditions({c for c, m in cells if m == "penguin"})
    if not any(results.stat("alpha_first_mean", c, "penguin").n for c in conditions):
        return []
    lines = [
        "## Alpha diagnostics",
        "",
        "PEnGUiN's alpha over training (`symmetry_score/*` of `progress.csv`: the policy network's alpha over every "
        "node of each rollout), initial (first rollout) and final (mean of the last 10% of rollouts), mean ± s.e. "
        "over seeds, with the paired change final - initial [95% CI]:",
        "",
        "| condition | seeds | mean alpha: initial | final | change [95% CI] | min alpha: initial | final | "
        "change [95% CI] |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for condition in conditions:
        row = [condition, str(results.stat("alpha_first_mean", condition, "penguin").n)]
        for key in ("mean", "min"):
            first = results.metrics.get(f"alpha_first_{key}", {}).get((condition, "penguin"), {})
            final = results.metrics.get(f"alpha_final_{key}", {}).get((condition, "penguin"), {})
            seeds = sorted(set(first) & set(final))
            test = statistics.paired([final[s] for s in seeds], [first[s] for s in seeds])
            change = (
                f"{test.estimate:+.3f} [{test.low:+.3f}, {test.high:+.3f}]"
                if test.available
                else (f"{test.estimate:+.3f}" if seeds else "-")
            )
            row += [
                Stat.of([first[s] for s in seeds]).text(3),
                Stat.of([final[s] for s in seeds]).text(3),
                change,
            ]
        lines.append("| " + " | ".join(row) + " |")
    lines.append("")
    if results.heatmaps:
        axis_note = "over the grid's points with x > 0 and y > 0 (inside) and elsewhere (outside)"
        lines += [
            f"Heatmaps ({SAFETY_CONDITION}, `alpha_heatmap.png`, every seed): the trained estimator's alpha for an agent "
            f"node, mean {axis_note}:",
            "",
            "| seed | inside | outside | outside - inside |",
            "|---|---|---|---|",
        ]
        inside = results.metrics.get("heat_inside", {}).get((SAFETY_CONDITION, "penguin"), {})
        outside = results.metrics.get("heat_outside", {}).get((SAFETY_CONDITION, "penguin"), {})
        for seed in sorted(inside):
            lines.append(
                f"| {seed} | {inside[seed]:.3f} | {outside[seed]:.3f} | {outside[seed] - inside[seed]:+.3f} |"
            )
        lines.append("")
    lines += _decoy_section(results)
    return lines


def _decoy_section(results: Results) -> list[str]:
    objective = results.metrics.get("alpha_on_objectives", {})
    decoy = results.metrics.get("alpha_on_decoys", {})
    keys = [key for key in objective if key in decoy]
    if not keys:
        return []
    lines = [
        "Decoys: the trained policy's alpha on the real-objective nodes (Spread's landmarks, Tag's evader) and on the "
        "decoy nodes (same node type, told apart only by their place in the node order), mean over the observations "
        "of one deterministic episode of 2 copies, then over seeds; the difference is paired over seeds:",
        "",
        "| condition | model | seeds | alpha on objectives | alpha on decoys | objectives - decoys [95% CI] |",
        "|---|---|---|---|---|---|",
    ]
    for condition, model in sorted(keys):
        a, b = objective[(condition, model)], decoy[(condition, model)]
        seeds = sorted(set(a) & set(b))
        test = statistics.paired([a[s] for s in seeds], [b[s] for s in seeds])
        difference = (
            f"{test.estimate:+.3f} [{test.low:+.3f}, {test.high:+.3f}]"
            if test.available
            else f"{test.estimate:+.3f}"
        )
        lines.append(
            f"| {condition} | {model_name(model)} | {len(seeds)} | {Stat.of([a[s] for s in seeds]).text(3)} | "
            f"{Stat.of([b[s] for s in seeds]).text(3)} | {difference} |"
        )
    return lines + [""]


def _equivariance_note(results: Results) -> list[str]:
    relative = {
        m: results.stat("relative_equivariance_error", c, m)
        for c, m in results.cells()
        if results.stat("relative_equivariance_error", c, m).n
    }
    if not relative:
        return []
    return [
        "The trained policies' equivariance errors are in the table of every cell above (the column "
        "'equivariance error'); E2GN2 and EGNN are equivariant by construction and sit at float32 round-off.",
        "",
    ]


def _movement(results: Results, condition: str, key: str, digits: int = 2, percent: bool = False) -> str:
    """PEnGUiN's alpha statistic ``key`` (over the policy network's nodes), first rollout -> the
    last 10%, as means over seeds; ``-`` where its runs did not log it."""
    first = results.stat(f"alpha_first_{key}", condition, "penguin")
    final = results.stat(f"alpha_final_{key}", condition, "penguin")
    if first.n == 0 or final.n == 0:
        return "-"
    if percent:
        return f"{first.mean:.0%} -> {final.mean:.0%}"
    return f"{first.mean:.{digits}f} -> {final.mean:.{digits}f}"


def _shares_moved(results: Results, condition: str) -> str:
    low, high = (_movement(results, condition, key, percent=True) for key in ALPHA_SHARES)
    return "-" if low == "-" else f"{low} / {high}"


def _blend_section(results: Results) -> list[str]:
    ablation = next((c for c in results.claims if c.key == "A1"), None)
    cells = results.cells()
    conditions = _ordered_conditions({c for c, m in cells if m == "blend" and (c, "penguin") in cells})
    if ablation is None or not conditions:
        return []
    lines = [
        "## Does the learned score matter? (PEnGUiN against Blend)",
        "",
        "Blend is PEnGUiN's layer with alpha fixed at 0.5 on every node and no Equivariance Estimator, trained the same "
        "way: the difference between the two is what learning alpha adds.",
        "",
        "| condition | seeds | PEnGUiN final return | Blend final return | d [95% CI] | MDD | P(PEnGUiN > Blend) | "
        f"PEnGUiN mean alpha, start -> end | PEnGUiN nodes below {LOW_ALPHA:g} / above {HIGH_ALPHA:g}, start -> end |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    decided = 0
    near_half = 0
    for condition in conditions:
        a = results.metrics["final_return"].get((condition, "penguin"), {})
        b = results.metrics["final_return"].get((condition, "blend"), {})
        test = statistics.welch(list(a.values()), list(b.values()))
        decided += claims_module.verdict_of(test) != "tie" and test.available
        alpha = results.stat("alpha_final_mean", condition, "penguin")
        near_half += alpha.n > 0 and abs(alpha.mean - 0.5) <= ALPHA_MIN_EFFECT
        difference = f"{test.estimate:+.2f} [{test.low:+.2f}, {test.high:+.2f}]" if test.available else "-"
        poi = results.summary.improvement.get((condition, "blend"))
        lines.append(
            f"| {condition} | {min(len(a), len(b))} | {Stat.of(list(a.values())).text()} | "
            f"{Stat.of(list(b.values())).text()} | {difference} | {test.mdd:.2f} | {_interval(poi)} | "
            f"{_movement(results, condition, 'mean')} | {_shares_moved(results, condition)} |"
        )
    overall = results.summary.improvement.get(("MPE", "blend"))
    if ablation.verdict == "supports":
        verdict = (
            f"**Yes**: PEnGUiN improves on Blend over the MPE conditions (P = {_interval(overall)}): the learned score "
            "matters at this budget."
        )
    elif ablation.verdict == "contradicts":
        verdict = (
            f"**Yes, the other way**: Blend beats PEnGUiN over the MPE conditions (P = {_interval(overall)}): at this "
            "budget learning alpha costs return."
        )
    else:
        verdict = (
            f"**Not detectably** at this n: over the MPE conditions P = {_interval(overall)} includes 0.5, and "
            f"{decided} of {len(conditions)} per-condition differences are decided; the MDD column says how large a "
            "difference could go unseen."
        )
    lines += [
        "",
        verdict
        + f" PEnGUiN's final mean alpha is within {ALPHA_MIN_EFFECT} of Blend's fixed 0.5 in {near_half} of "
        f"{len(conditions)} conditions{': there the learned score has barely left where Blend fixes it' if near_half else ''}.",
        "",
    ]
    return lines


def _claims_section(results: Results) -> list[str]:
    rule = (claims_module.__doc__ or "").split("**The rule.**", 1)[-1].strip()
    lines = ["## Claims check", "", "**Rule.** " + " ".join(rule.split()), ""]
    lines += [
        "| claim | verdict | comparisons (Holm) | rank-based check | median MDD |",
        "|---|---|---|---|---|",
    ]
    for claim in results.claims:
        mdd = claim.median_mdd()
        lines.append(
            f"| {claim.key}: {claim.claim} | **{claim.verdict}** | {claim.counts()} | {claim.rank_counts()} | "
            f"{'-' if not math.isfinite(mdd) else f'{mdd:.2f}'} |"
        )
    differ = sum(len(claim.rank_disagreements()) for claim in results.claims)
    lines += [
        "",
        f"The rank-based check decides {differ} comparison(s) otherwise than the t-test"
        + (": they are marked **(rank-based: ...)** below." if differ else "."),
    ]
    lines.append("")
    for claim in results.claims:
        lines.append(f"**{claim.key}** ({claim.verdict}): {claim.claim} Test: {claim.test}.")
        lines.append("")
        lines += [f"- {comparison.text()}" for comparison in claim.comparisons]
        if claim.missing:
            lines.append(f"- missing runs for: {'; '.join(claim.missing)}")
        lines.append("")
    return lines


def _cell_failures(results: Results) -> dict[tuple[str, str], tuple[int, int | None, int]]:
    """Per cell: ``(runs, collapsed runs, runs with a diverged value network)``; collapsed by
    :func:`~sb3_penguin.experiments.reproduce.aggregation.collapsed` against the cell's own median
    (None without a random-action return)."""
    out = {}
    for (condition, model), records in results.cells().items():
        finals = [r.final_return for r in records if math.isfinite(r.final_return)]
        random = results.random.get(condition)
        median = float(np.median(finals)) if finals else math.nan
        failed = (
            sum(collapsed(final, median, random) for final in finals)
            if random is not None and finals
            else None
        )
        diverged = sum(bool(r.health) and value_network_diverged(r.health) for r in records)
        out[(condition, model)] = (len(records), failed, diverged)
    return out


def _settings(results: Results) -> str:
    """The budgets, seeds per cell, networks and algorithms of a grid's MPE runs, in one clause."""
    mpe = [r for r in results.records if r.env_id in MPE_IDS]
    budgets = sorted({int(r.cell.get("steps") or r.config.get("num_timesteps") or 0) for r in mpe})
    seeds = Counter(len(records) for (c, _), records in results.cells().items() if c in MPE_IDS)
    graph = [r for r in mpe if r.policy in NETWORK_MODELS]
    networks = Counter(
        "bounded" if stored_spec(r.cell).get("policy_kwargs", {}).get("bounded") else "the paper's"
        for r in graph
        if r.cell
    )
    algos = Counter(r.cell.get("algo") or "ppo" for r in mpe)
    return (
        f"{', '.join(f'{b:,}' for b in budgets)} agent-steps per MPE run, "
        f"{'/'.join(str(n) for n in sorted(seeds))} seeds per cell, "
        + ", ".join(f"{kind} networks in {_runs(n)}" for kind, n in networks.items())
        + ", "
        + ", ".join(f"{algo} in {_runs(n)}" for algo, n in algos.items())
    )


def comparison_section(results: Results, baseline: Results, name: str) -> list[str]:
    """Every cell and claim of ``results`` set against the same in ``baseline`` (the results folder ``name``)."""
    here, there = _cell_failures(results), _cell_failures(baseline)
    cells = sorted(set(here) & set(there))
    lines = [
        f"## Against {name}",
        "",
        f"Every cell that both grids trained: final return and AUC (mean ± s.e. across seeds), runs that collapsed "
        f"(a final return less than halfway from random actions to the cell's median) and runs whose value network "
        f"diverged, out of the cell's runs; {name} first, then this grid.",
        "",
        f"- {name}: {_settings(baseline)}.",
        f"- This grid: {_settings(results)}.",
        "",
        "| condition | model | final return | AUC | collapsed | value network diverged |",
        "|---|---|---|---|---|---|",
    ]

    def count(value: int | None, runs: int) -> str:
        return "-" if value is None else f"{value}/{runs}"

    for condition in _ordered_conditions({c for c, _ in cells}):
        for model in _ordered_models({m for c, m in cells if c == condition}):
            key = (condition, model)
            texts = []
            for metric in ("final_return", "auc"):
                before, after = baseline.stat(metric, *key), results.stat(metric, *key)
                texts.append(f"{before.text()} -> {after.text()}")
            (n0, c0, d0), (n1, c1, d1) = there[key], here[key]
            lines.append(
                f"| {condition} | {model_name(model)} | {texts[0]} | {texts[1]} | {count(c0, n0)} -> {count(c1, n1)} | "
                f"{d0}/{n0} -> {d1}/{n1} |"
            )
    totals = [
        (
            sum(v[1] or 0 for v in table.values()),
            sum(v[2] for v in table.values()),
            sum(v[0] for v in table.values()),
        )
        for table in ({k: there[k] for k in cells}, {k: here[k] for k in cells})
    ]
    lines += [
        "",
        f"Over these cells: {totals[0][0]} collapsed and {totals[0][1]} diverged value networks of {_runs(totals[0][2])} "
        f"in {name}, against {totals[1][0]} and {totals[1][1]} of {_runs(totals[1][2])} here.",
        "",
        "Every claim's verdict in both, each computed here with the rule of the claims check above:",
        "",
        f"| claim | {name} | this grid |",
        "|---|---|---|",
    ]
    verdicts = {claim.key: claim for claim in baseline.claims}
    for claim in results.claims:
        old = verdicts.get(claim.key)
        lines.append(
            f"| {claim.key}: {claim.claim} | {old.verdict if old else '-'} ({old.counts() if old else 'not tested'}) | "
            f"**{claim.verdict}** ({claim.counts()}) |"
        )
    return lines + [""]


def _baseline_section(results: Results, preset_name: str | None) -> list[str]:
    """:func:`comparison_section` against the preset's committed results folder, if it names one."""
    preset = _preset(results, preset_name)
    if preset is None or not preset.compare_with:
        return []
    folder = REPOSITORY / preset.compare_with
    if not (folder / RECORDS_FILE).is_file():
        return [f"## Against {preset.compare_with}", "", f"Not compared: {folder} has no {RECORDS_FILE}.", ""]
    return comparison_section(results, collect(folder), preset.compare_with)


def _left_out_section(results: Results, preset_name: str | None) -> list[str]:
    """The paper's conditions that the preset does not train, and why."""
    preset = _preset(results, preset_name)
    if preset is None or not preset.left_out:
        return []
    lines = ["## Conditions not trained here", ""]
    lines += [f"- **{condition}**: {why}" for condition, why in preset.left_out.items()]
    return lines + [""]


#: The figure a report opens with, before any number.
OPENING_FIGURE = "learning_curves.png"


def _opening_figure(figures: dict[str, Path | None]) -> list[str]:
    if figures.get(OPENING_FIGURE) is None:
        return []
    text = FIGURE_TEXT[OPENING_FIGURE]
    return [f"![{text}]({OPENING_FIGURE})", "", f"*{text[:1].upper()}{text[1:]}.*", ""]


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
        f"Report written by `{command or f'make reproduce PRESET={preset_name or out.name}'}` on "
        f"{results.made.get('written') or time.strftime('%Y-%m-%d %H:%M')}"
        + (f"; {len(results.records)} of {planned} planned runs are finished." if planned else "."),
        "",
        *_opening_figure(figures),
        *_provenance(results),
        "",
        *_power_section(results),
        "",
        "## Results",
        "",
        "Return = per-agent episode return (higher is better). **Final return**: mean over the episodes of the last "
        "10% of agent-steps; **AUC**: mean of the 20-bin learning curve (area under it / budget); both mean ± s.e. "
        "across seeds, best of each condition in bold (bold is the highest mean, not a significance test), and the "
        "IQM across seeds with its 95% stratified-bootstrap interval, beside it the median and, of the final return, "
        "the share of seeds below the condition's random-action return (its row 'random actions'; - where it has "
        "none). A mean far below the IQM and the median, with seeds below random, is a cell where some seeds "
        "collapsed. "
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
        *_equivariance_note(results),
        *_health_section(results),
        *_time_section(results, preset_name),
        *_aggregate_section(results),
        *_hand_alpha_section(results),
        *_sweep_section(results),
        *_alpha_section(results),
        *_blend_section(results),
        *_claims_section(results),
        *_baseline_section(results, preset_name),
        *_left_out_section(results, preset_name),
        "## Figures",
        "",
    ]
    for name, path in figures.items():
        if path is None:
            lines.append(f"- `{name}`: not made (this results folder has no runs for it)")
        elif name == OPENING_FIGURE:
            lines += [f"- `{name}`: {FIGURE_TEXT.get(name, '')} (at the top of this report)", ""]
        else:
            lines += [f"- `{name}`: {FIGURE_TEXT.get(name, '')}", "", f"![{name}]({name})", ""]
    lines += [
        "",
        "## Files",
        "",
        "`records.jsonl.gz` (one JSON record per run, gzip'd: what every table here is computed from), "
        "`curves.csv` (condition, env, model, policy, seed, step, return: the binned curves), `alpha.csv` "
        "(alpha mean/min/max per rollout), `runs.csv` (one row per run), `summary.csv` (mean, s.e. and IQM with its "
        "interval, the median and the share of seeds below random actions per cell), `alpha_heatmap.csv` (seed, x, "
        "y, alpha), `claims.json` (every comparison with its interval, p-value, MDD, Holm step, adjusted p-value and "
        "rank-based check), `statistics.json` (the rliable estimates with the mean, median and share below random of "
        "each, the normalisation, the performance profiles), `provenance.json`, `plan.yml` (the grid), `grid.log` "
        "(what the runner did).",
        "",
    ]
    path = out / "results.md"
    path.write_text("\n".join(lines))
    return path
