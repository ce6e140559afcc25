"""A resumable grid of training runs (env x policy x seed) and its aggregation.

Each run is :func:`sb3_penguin.train.train` in a worker process with its torch threads set, and
writes to ``<out>/runs/<env>/<policy>/<seed>/``. A finished run (its ``config.yml`` says
``finished`` and not ``interrupted``) is skipped; a half-finished one is moved aside to
``<seed>.incomplete-<time>`` (never deleted) and restarted. Aggregation reads every run's
``monitor.csv`` into ``curves.csv`` and writes ``summary.md`` (and ``curves.png`` with matplotlib).

Example (the learning check of the policy issue)::

    python -m sb3_penguin.grid --preset learning-check --workers 2
"""

from __future__ import annotations

import argparse
import csv
import json
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

#: Named grids. ``steps`` are agent-steps per run.
PRESETS: dict[str, dict[str, Any]] = {
    "learning-check": {
        "envs": ["Spread-v0", "SpreadBias-v0"],
        "policies": ["penguin", "e2gn2", "gnn", "mlp"],
        "seeds": [0],
        "steps": 150_000,
    },
    "smoke": {"envs": ["Spread-v0"], "policies": ["gnn", "mlp"], "seeds": [0], "steps": 200, "n_envs": 1},
}


@dataclass(frozen=True)
class Run:
    """One cell of the grid."""

    env_id: str
    policy: str
    seed: int
    steps: int
    n_envs: int | None = None

    def directory(self, out: Path) -> Path:
        return out / "runs" / self.env_id / self.policy / str(self.seed)


def is_finished(run_dir: Path) -> bool:
    """Whether ``run_dir`` holds a run that ended normally."""
    config_path = run_dir / "config.yml"
    if not (run_dir / "model.zip").is_file() or not config_path.is_file():
        return False
    config = yaml.safe_load(config_path.read_text())
    return bool(config.get("finished")) and not config.get("interrupted")


def _execute(run: Run, out: Path, threads: int) -> str:
    from sb3_penguin.train import train

    run_dir = run.directory(out)
    if is_finished(run_dir):
        return f"skip {run_dir} (finished)"
    if run_dir.exists():
        aside = run_dir.with_name(f"{run_dir.name}.incomplete-{time.strftime('%Y%m%d-%H%M%S')}")
        run_dir.rename(aside)
    # train() creates <log_root>/<env>/<policy>/<seed>, which is exactly run_dir here.
    made = train(
        run.env_id,
        run.policy,
        steps=run.steps,
        seed=run.seed,
        n_envs=run.n_envs,
        log_root=out / "runs",
        progress_bar=False,
        verbose=0,
        threads=threads,
    )
    assert made == run_dir, (made, run_dir)
    return f"done {run_dir}"


def run_grid(runs: list[Run], out: Path, workers: int = 1, threads: int = 1) -> None:
    """Run every cell (skipping finished ones) on a process pool of ``workers``."""
    out.mkdir(parents=True, exist_ok=True)
    if workers <= 1:
        for run in runs:
            print(_execute(run, out, threads), flush=True)
        return
    with ProcessPoolExecutor(workers) as pool:
        for message in pool.map(_execute, runs, [out] * len(runs), [threads] * len(runs)):
            print(message, flush=True)


def read_monitor(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Per-agent episode returns of a VecMonitor CSV and the agent-steps consumed when each ended."""
    with path.open() as handle:
        handle.readline()  # VecMonitor's JSON header
        rows = list(csv.DictReader(handle))
    rows.sort(key=lambda row: float(row["t"]))
    returns = np.array([float(row["r"]) for row in rows])
    steps = np.cumsum([int(row["l"]) for row in rows])
    return steps, returns


def random_action_return(env_id: str, episodes: int = 50, seed: int = 0) -> float:
    """Mean per-agent episode return of uniform random forces in [-1, 1]^2."""
    import penguin_envs

    env = penguin_envs.make_vec_env(env_id, n_envs=1, seed=seed)
    rng = np.random.default_rng(seed)
    env.reset()
    totals, running = [], np.zeros(env.num_envs)
    while len(totals) < episodes * env.num_envs:
        _, rewards, dones, _ = env.step(rng.uniform(-1, 1, (env.num_envs, 2)).astype(np.float32))
        running += rewards
        for slot in np.flatnonzero(dones):
            totals.append(running[slot])
            running[slot] = 0.0
    return float(np.mean(totals))


def aggregate(out: Path, n_bins: int = 10) -> list[dict[str, Any]]:
    """Write ``curves.csv`` and ``summary.md`` (and ``curves.png``) for every finished run under ``out``."""
    curves, summary = [], []
    for run_dir in sorted((out / "runs").glob("*/*/*")):
        if not is_finished(run_dir) or not (run_dir / "monitor.csv").is_file():
            continue
        env_id, policy, seed = run_dir.parts[-3], run_dir.parts[-2], run_dir.parts[-1]
        steps, returns = read_monitor(run_dir / "monitor.csv")
        edges = np.linspace(0, steps[-1], n_bins + 1)
        for low, high in zip(edges[:-1], edges[1:]):
            inside = (steps > low) & (steps <= high)
            if inside.any():
                curves.append(
                    {
                        "env": env_id,
                        "policy": policy,
                        "seed": seed,
                        "step": int(high),
                        "return": returns[inside].mean(),
                    }
                )
        tail = returns[steps > 0.9 * steps[-1]]
        head = returns[steps <= max(0.1 * steps[-1], steps[0])]
        summary.append(
            {
                "env": env_id,
                "policy": policy,
                "seed": seed,
                "agent_steps": int(steps[-1]),
                "first_10pct": float(head.mean()),
                "last_10pct": float(tail.mean()),
                "mean_over_run": float(returns.mean()),
            }
        )
    with (out / "curves.csv").open("w", newline="") as handle:
        writer = csv.DictWriter(handle, ["env", "policy", "seed", "step", "return"])
        writer.writeheader()
        writer.writerows(curves)
    envs = sorted({row["env"] for row in summary})
    randoms = {env_id: random_action_return(env_id) for env_id in envs}
    lines = [
        "| env | policy | seed | agent-steps | return, first 10% | return, last 10% | mean over run |",
        "|---|---|---|---|---|---|---|",
    ]
    for row in summary:
        lines.append(
            f"| {row['env']} | {row['policy']} | {row['seed']} | {row['agent_steps']} | "
            f"{row['first_10pct']:.2f} | {row['last_10pct']:.2f} | {row['mean_over_run']:.2f} |"
        )
    for env_id, value in randoms.items():
        lines.append(f"| {env_id} | random actions | - | - | - | {value:.2f} | {value:.2f} |")
    (out / "summary.md").write_text(
        "Mean episode return per agent (higher is better), from each run's monitor.csv.\n\n"
        + "\n".join(lines)
        + "\n"
    )
    (out / "summary.json").write_text(json.dumps({"runs": summary, "random_actions": randoms}, indent=2))
    _plot(out, curves, randoms)
    return summary


def _plot(out: Path, curves: list[dict[str, Any]], randoms: dict[str, float]) -> None:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("matplotlib is not installed (pip install -e '.[plots]'): no curves.png")
        return
    envs = sorted({row["env"] for row in curves})
    fig, axes = plt.subplots(1, len(envs), figsize=(5 * len(envs), 3.6), squeeze=False)
    for ax, env_id in zip(axes[0], envs):
        for policy in sorted({row["policy"] for row in curves if row["env"] == env_id}):
            rows = [row for row in curves if row["env"] == env_id and row["policy"] == policy]
            by_step: dict[int, list[float]] = {}
            for row in rows:
                by_step.setdefault(row["step"], []).append(row["return"])
            x = sorted(by_step)
            ax.plot(x, [np.mean(by_step[s]) for s in x], label=policy)
        ax.axhline(randoms[env_id], color="grey", linestyle="--", label="random")
        ax.set_title(env_id)
        ax.set_xlabel("agent-steps")
        ax.set_ylabel("episode return per agent")
    axes[0][0].legend()
    fig.tight_layout()
    fig.savefig(out / "curves.png", dpi=100)
    plt.close(fig)


def main(argv: list[str] | None = None) -> None:
    """Command-line entry point."""
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--preset", default="learning-check", choices=sorted(PRESETS))
    parser.add_argument("--out", type=Path, default=None, help="results folder (default results/<preset>)")
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--threads", type=int, default=1, help="torch threads per worker")
    parser.add_argument("--steps", type=int, default=None, help="override the preset's agent-steps per run")
    args = parser.parse_args(argv)
    preset = PRESETS[args.preset]
    out = args.out or Path("results") / args.preset
    runs = [
        Run(env_id, policy, seed, args.steps or preset["steps"], preset.get("n_envs"))
        for env_id in preset["envs"]
        for policy in preset["policies"]
        for seed in preset["seeds"]
    ]
    run_grid(runs, out, args.workers, args.threads)
    summary = aggregate(out)
    print((out / "summary.md").read_text())
    print(f"{len(summary)} runs aggregated under {out}")


if __name__ == "__main__":
    main()
