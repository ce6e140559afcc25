"""The KL early stop check: PPO with SB3's ``target_kl`` against the same runs without KL control.

The cells (:data:`CELLS`: SpreadBias-v0 and SpreadSafety-v0 x {PEnGUiN, E2GN2, Blend, GNN}, seed 1,
the medium budget) train again with ``target_kl`` over the zoo YAML (:func:`train_cells`; SB3's
printed early stops are kept in each run's ``train.log``). :func:`summarise` compares every run
with the same cell of the medium grid, trained without it (training is deterministic at one
thread, so that run is what the same command gives without the early stop), in one row per cell
of ``runs.csv``; :func:`write_report` writes ``results.md`` from that table alone. :func:`probe`
replays one update of a run without ``target_kl``, one optimizer step, and reports which samples
and which parameter tensors moved the policy.

The runs train under the git-ignored :data:`RAW` (their raw logs are not committed);
``results/kl-check/`` keeps ``runs.csv``, ``results.md`` and ``probe.md``. Examples::

    python -m sb3_penguin.experiments.kl_check train              # 8 runs, 2 at a time: about 25 min
    python -m sb3_penguin.experiments.kl_check summarise --baseline results/medium --out results/kl-check
    python -m sb3_penguin.experiments.kl_check report --out results/kl-check
    python -m sb3_penguin.experiments.kl_check probe --env SpreadSafety-v0 --policy penguin --seed 1 --update 21
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import csv
import io
import math
import re
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any, cast

import numpy as np
import torch as th
import yaml
from stable_baselines3 import PPO

from sb3_penguin.experiments.reproduce.aggregation import (
    DIVERGED_RATIO,
    JUMP_KL,
    RunRecord,
    load_run,
    value_network_diverged,
)
from sb3_penguin.experiments.reproduce.claims import model_name
from sb3_penguin.experiments.reproduce.presets import MEDIUM_MPE_STEPS

#: ``(env ID, policy)`` of every cell the check trains.
CELLS = tuple(
    (env_id, policy)
    for env_id in ("SpreadBias-v0", "SpreadSafety-v0")
    for policy in ("penguin", "e2gn2", "blend", "gnn")
)
#: The seed of every cell (a seed the medium grid trained).
SEED = 1
#: SB3's ``target_kl``: the nearest SB3 setting to RLlib's KL target.
TARGET_KL = 0.01
#: Where :func:`train_cells` trains (git-ignored).
RAW = Path("logs") / "raw" / "kl-check"
#: The table of a results folder that :func:`write_report` reads.
TABLE = "runs.csv"
#: What SB3's PPO prints when ``target_kl`` ends an update's epochs.
STOP = re.compile(r"Early stopping at step (\d+) due to reaching max kl: ([0-9.e+-]+)")
#: The columns of one side of a row: the run without ``target_kl`` (no prefix) or with it (``kl_``).
SIDE = ("final_return", "max_approx_kl", "jumps", "updates", "diverged", "diverged_at_end")
#: Every column of :data:`TABLE`, in order.
COLUMNS = (
    "condition",
    "model",
    "seed",
    "target_kl",
    *SIDE,
    *(f"kl_{name}" for name in SIDE),
    "early_stops",
    "first_epoch_stops",
    "max_first_epoch_kl",
    "first_difference",
)
_INTEGERS = {"seed", "jumps", "updates", "kl_jumps", "kl_updates", "early_stops", "first_epoch_stops"}
_FLAGS = {"diverged", "diverged_at_end", "kl_diverged", "kl_diverged_at_end"}


def finished(run_dir: Path) -> bool:
    """Whether ``run_dir`` holds a run that trained to its end (``config.yml`` says so)."""
    path = Path(run_dir) / "config.yml"
    if not path.is_file():
        return False
    config = yaml.safe_load(path.read_text()) or {}
    return bool(config.get("finished")) and not config.get("interrupted")


def train_command(
    env_id: str, policy: str, seed: int, steps: int, target_kl: float | None, log_dir: Path
) -> list[str]:
    """The ``python -m sb3_penguin.experiments.train`` command of one run: one torch thread, SB3's
    verbose output (its early stops) on stdout, ``target_kl`` over the zoo YAML unless None."""
    command = [sys.executable, "-m", "sb3_penguin.experiments.train", "--env", env_id, "--policy", policy]
    command += ["--seed", str(seed), "--steps", str(steps), "--threads", "1", "--log-dir", str(log_dir)]
    command += ["--no-progress-bar"]
    if target_kl is not None:
        command += ["--hyperparams", f"target_kl:{target_kl!r}"]
    return command


def train_cells(
    raw: Path = RAW,
    cells: Sequence[tuple[str, str]] = CELLS,
    seed: int = SEED,
    steps: int = MEDIUM_MPE_STEPS,
    target_kl: float | None = TARGET_KL,
    workers: int = 2,
) -> list[Path]:
    """Train every cell that ``<raw>/runs/`` has not finished, ``workers`` at a time, each in its
    own process (:func:`train_command`) in ``<raw>/staging/``; a finished run moves to
    ``<raw>/runs/<env>/<policy>/<seed>/`` with its stdout as ``train.log``.

    :param target_kl: None trains without it (what the medium grid's runs are).
    :return: the run folders of ``cells``.
    :raises RuntimeError: naming the log of a run that failed (the others still train).
    """
    raw = Path(raw)

    def one(cell: tuple[str, str]) -> Path:
        env_id, policy = cell
        final = raw / "runs" / env_id / policy / str(seed)
        if finished(final):
            return final
        shutil.rmtree(final, ignore_errors=True)
        staging = raw / "staging" / f"{env_id}-{policy}-{seed}"
        shutil.rmtree(staging, ignore_errors=True)
        staging.mkdir(parents=True)
        log = staging / "train.log"
        with log.open("w") as handle:
            done = subprocess.run(
                train_command(env_id, policy, seed, steps, target_kl, staging),
                stdout=handle,
                stderr=subprocess.STDOUT,
                check=False,
            )
        run_dir = staging / env_id / policy / str(seed)
        if done.returncode or not finished(run_dir):
            raise RuntimeError(f"{env_id}/{policy}/{seed} failed (exit status {done.returncode}): see {log}")
        log.rename(run_dir / "train.log")
        final.parent.mkdir(parents=True, exist_ok=True)
        run_dir.rename(final)
        shutil.rmtree(staging)
        return final

    with ThreadPoolExecutor(max_workers=max(1, workers)) as pool:
        folders = list(pool.map(one, cells))
    with contextlib.suppress(OSError):
        (raw / "staging").rmdir()
    return folders


def _train_column(run_dir: Path, column: str) -> list[float]:
    with (Path(run_dir) / "progress.csv").open() as handle:
        return [float(row[column]) for row in csv.DictReader(handle) if row.get(column)]


def first_difference(baseline: Path, run_dir: Path) -> int | None:
    """The first update (1-based) whose logged value loss differs between the two runs (None if
    none does): the first update that the early stop cut short."""
    pairs = zip(_train_column(baseline, "train/value_loss"), _train_column(run_dir, "train/value_loss"))
    for update, (a, b) in enumerate(pairs, start=1):
        if a != b:
            return update
    return None


def early_stops(log: str) -> tuple[int, int, float]:
    """SB3's early stops in a run's stdout: how many, how many in the first epoch (an update has 2
    minibatches per epoch, so those follow a single optimizer step) and their largest ``approx_kl``
    (NaN without any)."""
    stops = [(int(m.group(1)), float(m.group(2))) for m in map(STOP.search, log.splitlines()) if m]
    first = [kl for epoch, kl in stops if epoch == 0]
    return len(stops), len(first), max(first) if first else math.nan


def _side(record: RunRecord, prefix: str = "") -> dict[str, Any]:
    health = record.health
    return {
        f"{prefix}final_return": record.final_return,
        f"{prefix}max_approx_kl": health["max_approx_kl"],
        f"{prefix}jumps": int(health["jumps"]),
        f"{prefix}updates": int(health["updates"]),
        f"{prefix}diverged": value_network_diverged(health),
        f"{prefix}diverged_at_end": value_network_diverged(health, at_end=True),
    }


def summarise(raw: Path, baseline: Path) -> list[dict[str, Any]]:
    """One row per finished run of ``<raw>/runs/``: the same cell of ``<baseline>/runs/`` (no KL
    control) and the run (``kl_`` columns), its early stops and the first update that differs.

    :param raw: where :func:`train_cells` trained.
    :param baseline: a results folder of the medium grid with its run folders (their raw logs).
    :raises FileNotFoundError: naming a baseline run that is not there.
    """
    rows = []
    for run_dir in sorted(Path(raw).glob("runs/*/*/*")):
        if not finished(run_dir):
            continue
        condition, model, seed = run_dir.parts[-3:]
        base_dir = Path(baseline) / "runs" / condition / model / seed
        if not finished(base_dir):
            raise FileNotFoundError(
                f"{base_dir} is missing: the medium grid's run of that cell, with its raw logs"
            )
        record = load_run(run_dir)
        stops, first, largest = early_stops((run_dir / "train.log").read_text())
        rows.append(
            {
                "condition": condition,
                "model": model,
                "seed": int(seed),
                "target_kl": record.config["hyperparams"].get("target_kl"),
                **_side(load_run(base_dir)),
                **_side(record, "kl_"),
                "early_stops": stops,
                "first_epoch_stops": first,
                "max_first_epoch_kl": largest,
                "first_difference": first_difference(base_dir, run_dir),
            }
        )
    return rows


def write_table(out: Path, rows: Sequence[Mapping[str, Any]]) -> Path:
    """``<out>/runs.csv`` of :func:`summarise`'s rows (floats as Python writes them: read back exactly)."""
    path = Path(out) / TABLE
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as handle:
        writer = csv.DictWriter(handle, COLUMNS, lineterminator="\n")
        writer.writeheader()
        writer.writerows({key: ("" if row[key] is None else row[key]) for key in COLUMNS} for row in rows)
    return path


def _value(key: str, text: str) -> Any:
    if key in ("condition", "model"):
        return text
    if key in _FLAGS:
        return text == "True"
    if text == "":
        return None
    return int(text) if key in _INTEGERS or key == "first_difference" else float(text)


def read_table(out: Path) -> list[dict[str, Any]]:
    """The rows of ``<out>/runs.csv`` as :func:`summarise` gave them."""
    with (Path(out) / TABLE).open(newline="") as handle:
        return [{key: _value(key, row[key]) for key in COLUMNS} for row in csv.DictReader(handle)]


def _side_text(row: Mapping[str, Any], prefix: str = "") -> str:
    diverged = "no"
    if row[f"{prefix}diverged"]:
        diverged = "yes, " + ("still at the end" if row[f"{prefix}diverged_at_end"] else "recovered")
    return " | ".join(
        [
            f"{row[f'{prefix}final_return']:.2f}",
            f"{row[f'{prefix}max_approx_kl']:.2g}",
            f"{row[f'{prefix}jumps']}/{row[f'{prefix}updates']}",
            diverged,
        ]
    )


def report(rows: Sequence[Mapping[str, Any]]) -> str:
    """``results.md`` of the rows of :func:`summarise` (from :data:`TABLE` alone)."""
    lines = []
    for row in rows:
        stops = f"{row['early_stops']} | {row['first_epoch_stops']}"
        if row["first_epoch_stops"]:
            stops += f" ({row['max_first_epoch_kl']:.2g})"
        difference = "none" if row["first_difference"] is None else str(row["first_difference"])
        lines.append(
            f"| {row['condition']} | {model_name(row['model'])} | {row['seed']} | {_side_text(row)} | "
            f"{_side_text(row, 'kl_')} | {stops} | {difference} |"
        )
    differences = [row["kl_final_return"] - row["final_return"] for row in rows]
    target_kl = ", ".join(sorted({f"{row['target_kl']:g}" for row in rows}))
    header = [
        "# PPO with SB3's KL early stop (`target_kl`)",
        "",
        "Each row: one cell of the medium grid, trained as in `results/medium/` (left, no KL control) and "
        f"again with `target_kl: {target_kl}` added to the zoo YAML (right; SB3 ends an update's epochs once a "
        "minibatch's `approx_kl` exceeds 1.5 x target_kl). Same seed, budget and code otherwise; training is "
        "deterministic at one thread, so the two runs are identical up to the first update the early stop cuts "
        "short (the last column: the first update whose value loss differs). Final return: the mean over the "
        f"last 10% of agent-steps; jumps: updates whose `train/approx_kl` exceeded {JUMP_KL:g}; diverged: an "
        f"update's value loss was more than {DIVERGED_RATIO:g} times the mean squared return of the episodes of "
        "the rollout it trained on (the training-health rule of the reproduction reports). Made by "
        "`python -m sb3_penguin.experiments.kl_check train`, then `summarise` (into `runs.csv`, from the raw "
        "logs of both runs of each cell) and `report` (this page, from `runs.csv`).",
        "",
        "| condition | model | seed | final return | max approx_kl | jumps | value network diverged "
        "| final return, target_kl | max approx_kl | jumps | value network diverged | early stops "
        "| of them after one step (largest approx_kl) | first update that differs |",
        "|---" * 14 + "|",
    ]
    counts = [sum(bool(row[key]) for row in rows) for key in ("diverged", "kl_diverged")]
    counts += [sum(row[key] > 0 for row in rows) for key in ("jumps", "kl_jumps")]
    footer = [
        "",
        f"Final return with target_kl minus without: mean {np.mean(differences):+.2f}, "
        f"per run {', '.join(f'{d:+.2f}' for d in differences)}.",
        f"Runs with a diverged value network: {counts[0]} of {len(rows)} without target_kl, {counts[1]} with it; "
        f"runs with at least one jump: {counts[2]} without, {counts[3]} with.",
    ]
    return "\n".join(header + lines + footer) + "\n"


def write_report(out: Path) -> Path:
    """``<out>/results.md`` from ``<out>/runs.csv``."""
    path = Path(out) / "results.md"
    path.write_text(report(read_table(out)))
    return path


class _Probed(Exception):
    """Ends training once the probed update is done."""


def _log_ratios(model: PPO, data: Any) -> np.ndarray:
    with th.no_grad():
        _, log_prob, _ = model.policy.evaluate_actions(data.observations, data.actions)
    return (log_prob - data.old_log_prob).numpy()


def _action_means(model: PPO, data: Any) -> np.ndarray:
    with th.no_grad():
        # The MPE action spaces are boxes: SB3's diagonal Gaussian, one torch Normal.
        normal = cast(th.distributions.Normal, model.policy.get_distribution(data.observations).distribution)
        return normal.mean.numpy()


@contextlib.contextmanager
def _patched_train(replacement: Callable[[PPO], None]) -> Iterator[None]:
    """``PPO.train`` replaced inside the block (``train()`` builds the model itself)."""
    original = PPO.train
    PPO.train = replacement  # type: ignore[method-assign,assignment]
    try:
        yield
    finally:
        PPO.train = original  # type: ignore[method-assign]


def _probe_lines(model: PPO, data: Any, before: dict[str, th.Tensor], header: str, top: int) -> list[str]:
    after = copy.deepcopy(model.policy.state_dict())
    log_ratio = _log_ratios(model, data)
    means_after = _action_means(model, data)
    model.policy.load_state_dict(before)
    means_before = _action_means(model, data)
    order = np.argsort(-np.abs(log_ratio))[:top]
    log_std = getattr(model.policy, "log_std", None)
    std = float(th.exp(log_std.detach()).mean()) if isinstance(log_std, th.Tensor) else math.nan
    lines = [
        header,
        "",
        f"Rollout of {log_ratio.size} samples; after the step |log ratio| has median "
        f"{np.median(np.abs(log_ratio)):.2g} and maximum {np.abs(log_ratio).max():.3g}; "
        f"SB3's approx_kl over the rollout: {np.mean(np.expm1(log_ratio) - log_ratio):.3g}. "
        f"Policy std (mean over action dims): {std:.3f}.",
        "",
        "| sample | log ratio | action mean before | after | max abs position in the observation |",
        "|---|---|---|---|---|",
    ]
    positions = data.observations["positions"].numpy()
    for i in order:
        lines.append(
            f"| {i} | {log_ratio[i]:.3g} | {np.array2string(means_before[i], precision=3)} | "
            f"{np.array2string(means_after[i], precision=3)} | {np.abs(positions[i]).max():.3g} |"
        )
    lines += [
        "",
        "Each parameter tensor's step alone (every other tensor at its value before the step): "
        "the largest |log ratio| it gives over the rollout, the 8 largest:",
        "",
        "| parameter | largest abs log ratio | largest abs step | largest abs value before |",
        "|---|---|---|---|",
    ]
    effects = []
    for name in before:
        tensor = before[name]
        # The state dict also holds the policy's bounds, a dict.
        if (
            not isinstance(tensor, th.Tensor)
            or not th.is_floating_point(tensor)
            or th.equal(tensor, after[name])
        ):
            continue
        model.policy.load_state_dict({**before, name: after[name]})
        step = (after[name] - before[name]).abs().max().item()
        effects.append(
            (float(np.abs(_log_ratios(model, data)).max()), name, step, before[name].abs().max().item())
        )
    for effect, name, step, value in sorted(effects, reverse=True)[:8]:
        lines.append(f"| `{name}` | {effect:.3g} | {step:.2g} | {value:.3g} |")
    return lines


def probe(env_id: str, policy: str, seed: int, update: int, top: int = 5, steps: int = 10**7) -> str:
    """Replay one update of a run, one optimizer step, and report what moved the policy (Markdown).

    Trains ``env_id``/``policy``/``seed`` as the medium grid does (the zoo YAML, one thread,
    without ``target_kl``; training is deterministic) up to update ``update``, then does only that
    update's first optimizer step (a tiny ``target_kl`` stops PPO after one minibatch step). On the
    whole rollout it reports the ``top`` samples whose log-probability ratio moved most, their
    observations' largest position, and the parameter tensors whose step alone moves them most
    (every other tensor at its value before the step).

    :param update: the 1-based index of the update.
    :param steps: the training budget (the run ends at the update, or here).
    :raises RuntimeError: when training ends before ``update``.
    """
    from sb3_penguin.experiments import train as train_module
    from sb3_penguin.experiments.run_config import RunConfig

    original = PPO.train
    report_lines: list[str] = []
    calls = 0

    def probed_train(model: PPO) -> None:
        nonlocal calls
        calls += 1
        if calls < update:
            original(model)
            return
        before = copy.deepcopy(model.policy.state_dict())
        model.target_kl = 1e-12  # stops at the second minibatch: one optimizer step
        original(model)
        data = next(model.rollout_buffer.get(batch_size=None))
        header = f"# One optimizer step of update {update}: {env_id}, {policy}, seed {seed}"
        report_lines.extend(_probe_lines(model, data, before, header, top))
        raise _Probed

    with (
        _patched_train(probed_train),
        tempfile.TemporaryDirectory() as log_root,
        contextlib.redirect_stdout(io.StringIO()),
    ):
        try:
            config = RunConfig.resolve(env_id=env_id, policy=policy, seed=seed, steps=steps, threads=1)
            train_module.train(config=config, log_root=Path(log_root), progress_bar=False, verbose=0)
        except _Probed:
            pass
    if not report_lines:
        raise RuntimeError(f"training ended before update {update}")
    return "\n".join(report_lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    """Command line: ``train``, ``summarise``, ``report`` or ``probe``; returns the exit status."""
    parser = argparse.ArgumentParser(
        prog="python -m sb3_penguin.experiments.kl_check",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    commands = parser.add_subparsers(dest="command", required=True)
    train = commands.add_parser("train", help="train every cell with target_kl (the finished ones are kept)")
    train.add_argument("--raw", type=Path, default=RAW, help=f"where the runs train (default {RAW})")
    train.add_argument("--target-kl", type=float, default=TARGET_KL)
    train.add_argument("--steps", type=int, default=MEDIUM_MPE_STEPS)
    train.add_argument("--workers", type=int, default=2)
    summary = commands.add_parser(
        "summarise", help="compare the runs with the medium grid's: runs.csv and results.md"
    )
    summary.add_argument("--raw", type=Path, default=RAW)
    summary.add_argument(
        "--baseline",
        type=Path,
        default=Path("results/medium"),
        help="a medium-grid folder with its run folders",
    )
    summary.add_argument("--out", type=Path, default=Path("results/kl-check"))
    rebuild = commands.add_parser("report", help="results.md from runs.csv")
    rebuild.add_argument("--out", type=Path, default=Path("results/kl-check"))
    replay = commands.add_parser("probe", help="replay one update, one optimizer step; prints Markdown")
    replay.add_argument("--env", default="SpreadSafety-v0")
    replay.add_argument("--policy", default="penguin")
    replay.add_argument("--seed", type=int, default=SEED)
    replay.add_argument("--update", type=int, default=21, help="1-based index of the update to replay")
    replay.add_argument("--top", type=int, default=5, help="samples to show")
    args = parser.parse_args(argv)
    if args.command == "train":
        try:
            folders = train_cells(args.raw, target_kl=args.target_kl, steps=args.steps, workers=args.workers)
        except RuntimeError as error:
            print(f"error: {error}", file=sys.stderr)
            return 1
        print(f"{len(folders)} runs finished under {args.raw / 'runs'}")
    elif args.command == "summarise":
        print(f"wrote {write_table(args.out, summarise(args.raw, args.baseline))}")
        print(f"wrote {write_report(args.out)}")
    elif args.command == "report":
        print(f"wrote {write_report(args.out)}")
    else:
        print(probe(args.env, args.policy, args.seed, args.update, args.top), end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
