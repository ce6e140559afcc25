"""How a graph policy's outputs grow when the observed geometry is scaled.

Every observed position of a fresh reset is multiplied by a scale ``s`` (inference only), and the
largest action-mean norm and the largest ``|V|`` are read against ``s`` and against the largest
distance between two nodes of one observation. MPE applies the action clipped to norm
``MAX_FORCE = 1``, so an action mean far above 1 is a magnitude that the likelihood sees and the
environment ignores.

Example::

    python -m sb3_penguin.experiments.output_growth --out results/output-growth

measures every graph model on Spread-v0 and TagSafety-v0, freshly initialised as the paper's
networks (``bounded=False``) and with the default bounds, and trained (the medium grid's seed-0
models, paper networks, copied into ``results/output-growth/models``, or where ``--models-from``
says), and writes ``growth.csv``, ``growth.png`` and ``results.md``.
"""

from __future__ import annotations

import argparse
import csv
import shlex
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch as th

from penguin_envs.graph import MASK, POSITIONS
from sb3_penguin.registry import ABLATION_MODELS, GRAPH_MODELS

#: Position scales of the measurement.
SCALES: tuple[float, ...] = (1.0, 2.0, 4.0, 8.0, 16.0)
#: The models measured by the study, every graph model of the registry: PEnGUiN and the ablations
#: that build its two branches first, then the other graph models.
MODELS: tuple[str, ...] = (
    "penguin",
    *ABLATION_MODELS,
    *(m for m in GRAPH_MODELS if m != "penguin"),
)
#: The envs measured by the study.
ENVS: tuple[str, ...] = ("Spread-v0", "TagSafety-v0")
#: The fresh networks of the study, by name: policy keywords over the zoo YAML's.
FRESH_NETWORKS: dict[str, dict[str, Any]] = {
    "fresh": {"bounded": False},  # the paper's networks
    "fresh, bounded": {},  # the defaults: the bounds of bounded=True
}
COLUMNS = ("env", "model", "network", "scale", "largest_distance", "action_norm", "value")


def reset_observations(
    env_id: str, env_kwargs: Mapping[str, Any] | None = None, copies: int = 8, seed: int = 0
):
    """``(venv, observations)``: the agents' graph observations of a fresh reset of ``copies`` copies."""
    import penguin_envs

    venv = penguin_envs.make_vec_env(env_id, n_envs=copies, seed=seed, **dict(env_kwargs or {}))
    return venv, venv.reset()


def largest_distance(obs: Mapping[str, np.ndarray]) -> float:
    """The largest distance between two real nodes of one observation, over the batch."""
    positions, mask = obs[POSITIONS], obs[MASK] > 0.5
    gaps = np.linalg.norm(positions[:, :, None] - positions[:, None, :], axis=-1)
    real = mask[:, :, None] & mask[:, None, :]
    return float(gaps[real].max())


def output_growth(
    policy: Any, obs: Mapping[str, np.ndarray], scales: Sequence[float] = SCALES
) -> list[dict[str, float]]:
    """For every scale: the largest node distance, action-mean norm and ``|V|`` with every
    observed position multiplied by it.

    :param policy: a graph actor-critic policy (an equivariant action head gives the action mean
        as a vector; other heads give the norm of the action output).
    :param obs: batched graph observations.
    :param scales: the position scales.
    """
    rows = []
    for scale in scales:
        scaled = {**obs, POSITIONS: obs[POSITIONS] * scale}
        tensors = policy.obs_to_tensor(scaled)[0]
        with th.no_grad():
            mean = policy.action_net(policy.mlp_extractor.forward_actor(tensors))
            value = policy.value_net(policy.mlp_extractor.forward_critic(tensors))
        rows.append(
            {
                "scale": float(scale),
                "largest_distance": largest_distance(scaled),
                "action_norm": float(mean.norm(dim=-1).max()),
                "value": float(value.abs().max()),
            }
        )
    return rows


def _fresh_policy(model: str, venv: Any, policy_kwargs: Mapping[str, Any]) -> Any:
    from stable_baselines3 import PPO

    from sb3_penguin.experiments.run_config import load_hyperparams, parse_policy_kwargs, resolve_class

    hyperparams = load_hyperparams(model, "Spread-v0")
    kwargs = {**parse_policy_kwargs(hyperparams.get("policy_kwargs")), **policy_kwargs}
    return PPO(resolve_class(hyperparams["policy"]), venv, seed=0, policy_kwargs=kwargs, n_steps=8).policy


def study(models_from: Path | None) -> list[dict[str, Any]]:
    """Every row of the study (:data:`COLUMNS`): fresh, bounded and (where found) trained networks."""
    from stable_baselines3 import PPO

    import sb3_penguin  # noqa: F401 - the policy aliases of the saved models

    rows: list[dict[str, Any]] = []
    for env_id in ENVS:
        venv, obs = reset_observations(env_id)
        for model in MODELS:
            networks = {name: _fresh_policy(model, venv, kw) for name, kw in FRESH_NETWORKS.items()}
            path = None if models_from is None else Path(models_from) / env_id / model / "0" / "model.zip"
            if path is not None and path.is_file():
                networks["trained"] = PPO.load(path, device="cpu").policy
            for network, policy in networks.items():
                for row in output_growth(policy, obs):
                    rows.append({"env": env_id, "model": model, "network": network, **row})
        venv.close()
    return rows


def write_study(rows: list[dict[str, Any]], out: Path, command: str) -> None:
    """``growth.csv``, ``growth.png`` (action-mean norm and ``|V|`` against the largest node
    distance) and ``results.md`` (the table at the smallest and the largest scale)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    from sb3_penguin.experiments.reproduce.plots import COLORS

    out.mkdir(parents=True, exist_ok=True)
    with (out / "growth.csv").open("w", newline="") as handle:
        writer = csv.DictWriter(handle, COLUMNS)
        writer.writeheader()
        writer.writerows({key: row[key] for key in COLUMNS} for row in rows)
    networks = list(dict.fromkeys(row["network"] for row in rows))
    styles = dict(zip(networks, ("--", ":", "-")))
    figure, axes = plt.subplots(2, len(ENVS), figsize=(5.5 * len(ENVS), 8), squeeze=False)
    for column, env_id in enumerate(ENVS):
        for row_index, quantity in enumerate(("action_norm", "value")):
            axis = axes[row_index][column]
            for model in MODELS:
                for network in networks:
                    points = [
                        r
                        for r in rows
                        if r["env"] == env_id and r["model"] == model and r["network"] == network
                    ]
                    if points:
                        axis.loglog(
                            [p["largest_distance"] for p in points],
                            [max(p[quantity], 1e-12) for p in points],
                            styles[network],
                            color=COLORS[model],
                            label=f"{model}, {network}",
                            marker="o",
                            markersize=3,
                        )
            axis.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
            axis.set_xlabel("largest node distance in an observation")
            axis.set_ylabel("largest action-mean norm" if quantity == "action_norm" else "largest |V|")
            axis.set_title(env_id)
            if quantity == "action_norm":
                axis.axhline(1.0, color="grey", linewidth=0.8)
    handles, labels = axes[0][0].get_legend_handles_labels()
    figure.legend(handles, labels, loc="lower center", ncol=len(MODELS), fontsize=7)
    figure.tight_layout(rect=(0, 0.08, 1, 1))
    figure.savefig(out / "growth.png", dpi=110)
    plt.close(figure)
    lines = [
        "# Output growth of the graph networks",
        "",
        f"Made by `{command}`. Every observed position of a fresh reset (8 copies, seed 0) multiplied by s;",
        "the largest action-mean norm and the largest |V| over the batch. The applied MPE force is the",
        "action clipped to norm 1. `fresh`: a new network of the paper (the zoo YAML with `bounded=False`);",
        "`fresh, bounded`: the same with the default bounds (`bounded=True`: every bound at 3 where the network",
        "has the equivariant branch, none for the GNN); `trained`: the medium grid's seed-0 model (paper networks).",
        "",
        "![growth](growth.png)",
        "",
        f"| env | model | network | action norm, s = {SCALES[0]:g} | s = {SCALES[-1]:g} | max abs V, s = {SCALES[0]:g} | s = {SCALES[-1]:g} |",
        "|---|---|---|---|---|---|---|",
    ]
    for env_id in ENVS:
        for model in MODELS:
            for network in networks:
                points = [
                    r for r in rows if r["env"] == env_id and r["model"] == model and r["network"] == network
                ]
                if points:
                    first, last = points[0], points[-1]
                    lines.append(
                        f"| {env_id} | {model} | {network} | {first['action_norm']:.3g} | "
                        f"{last['action_norm']:.3g} | {first['value']:.3g} | {last['value']:.3g} |"
                    )
    (out / "results.md").write_text("\n".join(lines) + "\n")


def main(argv: list[str] | None = None) -> None:
    """Command-line entry point."""
    parser = argparse.ArgumentParser(description="Output growth of the graph networks under scaled geometry.")
    parser.add_argument("--out", type=Path, default=Path("logs") / "output-growth")
    parser.add_argument(
        "--models-from",
        type=Path,
        default=Path("results") / "output-growth" / "models",
        help="<env>/<model>/0/model.zip of trained models (skipped where absent); the default holds "
        "copies of the medium grid's seed-0 models of the study",
    )
    args = parser.parse_args(argv)
    th.set_num_threads(1)
    given = sys.argv[1:] if argv is None else argv
    command = shlex.join(["python", "-m", "sb3_penguin.experiments.output_growth", *given])
    write_study(study(args.models_from), args.out, command)


if __name__ == "__main__":
    main()
