"""A known-answer check of the Equivariance Estimator on a task whose symmetry breaks in one region.

Every graph has ``n_nodes`` nodes at positions uniform in ``[-1, 1]^2``; node 0 is the agent.
Node 0's target is the mean offset to the other nodes, ``mean_j (p_j - p_0)`` (O(2)-equivariant),
except inside the region ``x > 0, y > 0`` (node 0's position), where it is the fixed vector
:data:`REGION_TARGET`, which no equivariant function can output. PEnGUiN, E2GN2 (alpha = 1) and
a GNN (alpha = 0) regress node 0's output coordinate ``u[:, 0]`` on it with Adam (MSE). The
expected answer: PEnGUiN's alpha of node 0 falls inside the region relative to outside, and
PEnGUiN fits the task faster than both fixed-alpha networks (E2GN2 cannot fit the region at all; a
GNN can, and catches up with longer training). On the same task without the region (the control)
no such gap appears.

``--estimator-lr-scales`` adds a row ``penguin_lr<scale>`` per scale other than 1: PEnGUiN with
the estimator's parameters at ``scale`` times the learning rate (:func:`make_optimizer`), trained
on the same seeds, to see whether a faster estimator moves alpha further.

The network computes alpha once from the inputs and every layer uses it, so the alpha measured
(:attr:`~sb3_penguin.networks.GraphOutput.alpha` of node 0) is the one that gates node
0's coordinate output.

Run ``python -m sb3_penguin.experiments.estimator_check --out results/estimator-check``: it
trains every model for several seeds, prints a table (at ``--checkpoint`` steps, the unit test's
length, and at the end) and writes ``estimator_check.json`` and ``estimator_check.png`` to
``--out``. ``tests/test_estimator.py`` runs the short version.
"""

from __future__ import annotations

import argparse
import json
import math
import shlex
import sys
import time
from pathlib import Path
from typing import Any, NamedTuple

import torch as th
import torch.nn.functional as F

from sb3_penguin.experiments.provenance import run_metadata
from sb3_penguin.networks import GraphNetwork, build_network
from sb3_penguin.registry import GRAPH_MODELS

#: The models compared: learned alpha, alpha = 1 and alpha = 0 (EGNN, alpha = 1 as E2GN2, is left out).
MODELS = tuple(m for m in GRAPH_MODELS if m != "egnn")
#: Node 0's target inside the region, a fixed direction.
REGION_TARGET = (1.0, 0.0)
#: One-hot node type: agent (node 0) or other.
N_FEATURES = 2
#: One vector channel, all zeros: the task has none, and this keeps the networks' default layout.
N_VECTORS = 1
#: The paper's Adam learning rate and minibatch size.
LEARNING_RATE = 3e-4
BATCH_SIZE = 256
#: Size and seed of the fixed held-out batch every model is evaluated on.
EVAL_SIZE = 2048
EVAL_SEED = 12345
#: Adam steps of the unit test (``tests/test_estimator.py``), reported separately by the script.
TEST_STEPS = 400


class TaskBatch(NamedTuple):
    """A batch of the task: the graph inputs, node 0's target and whether node 0 is in the region.

    :param positions: ``(B, N, 2)`` node positions.
    :param vectors: ``(B, N, 1, 2)`` vector channels (zeros).
    :param features: ``(B, N, 2)`` one-hot node types (agent, other).
    :param target: ``(B, 2)`` node 0's target coordinate.
    :param inside: ``(B,)`` True where node 0 lies in the region ``x > 0, y > 0``.
    """

    positions: th.Tensor
    vectors: th.Tensor
    features: th.Tensor
    target: th.Tensor
    inside: th.Tensor


class Evaluation(NamedTuple):
    """A network's loss and node 0's mean alpha on a held-out batch.

    :param step: Adam steps taken before the evaluation.
    :param loss: MSE of ``u[:, 0]`` against the target.
    :param alpha_inside: mean alpha of node 0 over the samples with node 0 in the region.
    :param alpha_outside: the same over the samples with node 0 outside it.
    """

    step: int
    loss: float
    alpha_inside: float
    alpha_outside: float


def in_region(positions: th.Tensor) -> th.Tensor:
    """Whether each point lies in the region where the symmetry breaks, ``x > 0, y > 0``.

    :param positions: ``(..., 2)`` points.
    :return: a boolean tensor of shape ``(...)``.
    """
    return (positions[..., 0] > 0) & (positions[..., 1] > 0)


def make_batch(batch_size: int, n_nodes: int, generator: th.Generator, region: bool = True) -> TaskBatch:
    """Sample a batch of the task.

    :param batch_size: number of graphs ``B``.
    :param n_nodes: nodes per graph ``N`` (node 0 is the agent).
    :param generator: the random generator positions are drawn from.
    :param region: False for the control task, equivariant everywhere.
    """
    positions = 2 * th.rand(batch_size, n_nodes, 2, generator=generator) - 1
    vectors = th.zeros(batch_size, n_nodes, N_VECTORS, 2)
    node_type = th.ones(batch_size, n_nodes, dtype=th.long)
    node_type[:, 0] = 0
    features = F.one_hot(node_type, N_FEATURES).float()
    target = (positions[:, 1:] - positions[:, :1]).mean(1)
    inside = in_region(positions[:, 0])
    if region:
        target = th.where(inside.unsqueeze(-1), th.tensor(REGION_TARGET), target)
    return TaskBatch(positions, vectors, features, target, inside)


def eval_batch(n_nodes: int, region: bool = True) -> TaskBatch:
    """The fixed held-out batch (the same for every model and seed).

    :param n_nodes: nodes per graph.
    :param region: False for the control task.
    """
    return make_batch(EVAL_SIZE, n_nodes, th.Generator().manual_seed(EVAL_SEED), region)


def node0_loss(net: GraphNetwork, batch: TaskBatch) -> tuple[th.Tensor, th.Tensor]:
    """MSE of node 0's output coordinate against the target, and node 0's alpha ``(B,)``.

    :param net: the network.
    :param batch: the inputs and target.
    """
    # Only node 0's output is trained, so the last layer runs for node 0 alone.
    out = net(batch.positions, batch.vectors, batch.features, agent_only=True)
    return F.mse_loss(out.u[:, 0], batch.target), out.alpha[:, 0]


def evaluate(net: GraphNetwork, batch: TaskBatch, step: int = 0) -> Evaluation:
    """Loss and node 0's mean alpha inside and outside the region on ``batch``.

    :param net: the network.
    :param batch: a held-out batch (it needs samples both inside and outside the region).
    :param step: Adam steps taken so far (stored in the result).
    """
    with th.no_grad():
        loss, alpha = node0_loss(net, batch)
    return Evaluation(
        step, loss.item(), alpha[batch.inside].mean().item(), alpha[~batch.inside].mean().item()
    )


def seeded_network(model: str, seed: int, **network_kwargs: Any) -> GraphNetwork:
    """The network of ``model`` for the task, its initial weights drawn after seeding torch with ``seed``.

    :param model: a graph model (:data:`~sb3_penguin.registry.GRAPH_MODELS`).
    :param seed: the seed of the initial weights.
    :param network_kwargs: passed to :func:`~sb3_penguin.networks.build_network`.
    """
    th.manual_seed(seed)
    return build_network(model, N_FEATURES, N_VECTORS, **network_kwargs)


def make_optimizer(
    net: GraphNetwork, learning_rate: float = LEARNING_RATE, estimator_lr_scale: float = 1.0
) -> th.optim.Adam:
    """Adam with the Equivariance Estimator's parameters at ``estimator_lr_scale`` times the learning rate.

    Two parameter groups, the estimator's (empty without one) and the rest; Adam updates every
    parameter on its own, so at scale 1 the steps are those of one group at ``learning_rate``.

    :param net: the network to optimize.
    :param learning_rate: Adam's learning rate of every parameter outside the estimator.
    :param estimator_lr_scale: the estimator's learning rate as a multiple of ``learning_rate``.
    :raises ValueError: for a scale that is not a finite number > 0, or other than 1 for a network
        without an estimator.
    """
    if not math.isfinite(estimator_lr_scale) or estimator_lr_scale <= 0:
        raise ValueError(f"estimator_lr_scale must be a finite number > 0, got {estimator_lr_scale!r}")
    if net.estimator is None and estimator_lr_scale != 1.0:
        raise ValueError(
            f"estimator_lr_scale={estimator_lr_scale!r} needs a network with an Equivariance Estimator"
        )
    estimator = [] if net.estimator is None else list(net.estimator.parameters())
    in_estimator = {id(p) for p in estimator}
    rest = [p for p in net.parameters() if id(p) not in in_estimator]
    groups: list[dict[str, Any]] = [
        {"params": estimator, "lr": learning_rate * estimator_lr_scale},
        {"params": rest},
    ]
    return th.optim.Adam(groups, lr=learning_rate)


def fit(
    net: GraphNetwork,
    optimizer: th.optim.Optimizer,
    seed: int,
    n_steps: int,
    n_nodes: int = 3,
    region: bool = True,
    eval_every: int = 0,
    batch_size: int = BATCH_SIZE,
) -> list[Evaluation]:
    """Train ``net`` on the task with ``optimizer`` and evaluate it on the held-out batch.

    :param net: the network, trained in place.
    :param optimizer: the optimizer of its parameters.
    :param seed: seeds the training batches.
    :param n_steps: optimizer steps.
    :param n_nodes: nodes per graph.
    :param region: False for the control task, equivariant everywhere.
    :param eval_every: also evaluate every this many steps (0: only before and after training).
    :param batch_size: graphs per step.
    :return: the evaluations, from step 0 to ``n_steps`` (the last is the final one).
    """
    generator = th.Generator().manual_seed(seed)
    held_out = eval_batch(n_nodes, region)
    history = [evaluate(net, held_out, 0)]
    for step in range(1, n_steps + 1):
        loss, _ = node0_loss(net, make_batch(batch_size, n_nodes, generator, region))
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        if step == n_steps or (eval_every and step % eval_every == 0):
            history.append(evaluate(net, held_out, step))
    return history


def train(
    model: str,
    seed: int,
    n_steps: int,
    n_nodes: int = 3,
    region: bool = True,
    eval_every: int = 0,
    learning_rate: float = LEARNING_RATE,
    batch_size: int = BATCH_SIZE,
    estimator_lr_scale: float = 1.0,
    **network_kwargs: Any,
) -> list[Evaluation]:
    """Train a model on the task with Adam, seeded, and evaluate it on the held-out batch.

    :param model: a graph model (:data:`~sb3_penguin.registry.GRAPH_MODELS`).
    :param seed: seeds the initial weights and the training batches.
    :param n_steps: Adam steps.
    :param n_nodes: nodes per graph.
    :param region: False for the control task, equivariant everywhere.
    :param eval_every: also evaluate every this many steps (0: only before and after training).
    :param learning_rate: Adam's learning rate.
    :param batch_size: graphs per Adam step.
    :param estimator_lr_scale: the Equivariance Estimator's learning rate as a multiple of
        ``learning_rate`` (:func:`make_optimizer`).
    :param network_kwargs: passed to :func:`~sb3_penguin.networks.build_network`.
    :return: the evaluations, from step 0 to ``n_steps`` (the last is the final one).
    """
    net = seeded_network(model, seed, **network_kwargs)
    optimizer = make_optimizer(net, learning_rate, estimator_lr_scale)
    return fit(net, optimizer, seed, n_steps, n_nodes, region, eval_every, batch_size)


def lr_row(scale: float) -> str:
    """The model row of PEnGUiN with the estimator's learning rate scaled by ``scale``, e.g. ``penguin_lr10``."""
    return f"penguin_lr{scale:g}"


def parse_scales(text: str) -> list[float]:
    """The scales of ``--estimator-lr-scales``: comma-separated finite numbers > 0, e.g. ``1,10``.

    :param text: the flag's value.
    :raises argparse.ArgumentTypeError: for anything else.
    """
    try:
        scales = [float(item) for item in text.split(",")]
    except ValueError:
        scales = []
    if not scales or not all(math.isfinite(scale) and scale > 0 for scale in scales):
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers > 0, got {text!r}")
    return scales


def _curves(history: list[Evaluation], with_alpha: bool) -> dict[str, Any]:
    record: dict[str, Any] = {
        "final_loss": history[-1].loss,
        "steps": [entry.step for entry in history],
        "loss": [entry.loss for entry in history],
    }
    if with_alpha:
        record["final_alpha_inside"] = history[-1].alpha_inside
        record["final_alpha_outside"] = history[-1].alpha_outside
        record["alpha_inside"] = [entry.alpha_inside for entry in history]
        record["alpha_outside"] = [entry.alpha_outside for entry in history]
    return record


def _mean(values: list[float]) -> float:
    return sum(values) / len(values)


def summarize(runs: dict[str, dict[str, Any]], step: int) -> dict[str, float]:
    """Means over seeds, at ``step``, of the loss and (where recorded) node 0's alpha.

    :param runs: one model's records, by seed (as in the JSON's ``runs``).
    :param step: an evaluated step.
    """
    at = [run["steps"].index(step) for run in runs.values()]
    summary = {"loss": _mean([run["loss"][i] for run, i in zip(runs.values(), at)])}
    if all("alpha_inside" in run for run in runs.values()):
        inside = _mean([run["alpha_inside"][i] for run, i in zip(runs.values(), at)])
        outside = _mean([run["alpha_outside"][i] for run, i in zip(runs.values(), at)])
        summary.update(alpha_inside=inside, alpha_outside=outside, alpha_gap=outside - inside)
    return summary


def plot(results: dict[str, Any], path: Path) -> None:
    """Loss curves of every model and, per PEnGUiN row, alpha of node 0 inside and outside the region.

    :param results: the JSON record written by :func:`main`.
    :param path: the PNG to write.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    colors = dict(zip(MODELS, ("tab:blue", "tab:orange", "tab:green")))
    extra_rows = [model for model in results["runs"] if model not in colors]
    colors.update(zip(extra_rows, ("tab:cyan", "tab:brown", "tab:olive", "tab:pink", "tab:gray")))
    penguin_rows = list(results["config"]["estimator_lr_scales"])
    checkpoint = results["config"]["checkpoint"]
    fig, (ax_loss, *alpha_axes) = plt.subplots(
        1, 1 + len(penguin_rows), figsize=(6 * (1 + len(penguin_rows)), 4.5)
    )
    for model, runs in results["runs"].items():
        for index, run in enumerate(runs.values()):
            label = model if index == 0 else None
            ax_loss.plot(run["steps"], run["loss"], color=colors.get(model), alpha=0.8, label=label)
    ax_loss.set_yscale("log")
    ax_loss.set_ylabel("held-out MSE of u[:, 0]")
    ax_loss.set_title("Loss, region task (one line per seed)")
    for model, ax_alpha in zip(penguin_rows, alpha_axes):
        curves = [("region", results["runs"][model], "-")]
        if model == "penguin":
            curves.append(("control", results["control"]["penguin"], ":"))
        for name, runs, style in curves:
            for index, run in enumerate(runs.values()):
                first = index == 0
                for side, color in (("inside", "tab:red"), ("outside", "tab:purple")):
                    label = f"{side} ({name})" if first else None
                    ax_alpha.plot(run["steps"], run[f"alpha_{side}"], style, color=color, label=label)
        ax_alpha.set_ylabel("mean alpha of node 0")
        ax_alpha.set_title(f"{model}'s alpha, node 0 inside vs outside x > 0, y > 0")
    if len(alpha_axes) > 1:
        # One alpha scale, so the rows' separations compare by eye.
        low = min(ax.get_ylim()[0] for ax in alpha_axes)
        high = max(ax.get_ylim()[1] for ax in alpha_axes)
        for ax in alpha_axes:
            ax.set_ylim(low, high)
    for ax in (ax_loss, *alpha_axes):
        # The unit test stops here.
        ax.axvline(checkpoint, color="grey", linewidth=0.8, linestyle="--", label="unit test")
        ax.set_xlabel("Adam steps")
        ax.legend(fontsize="small")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _table(results: dict[str, Any], step: int) -> str:
    """Per model and seed at ``step``: loss, and PEnGUiN's alpha of node 0 inside and outside."""
    lines = [f"{'model':<18}{'seed':>5}{'loss':>10}{'alpha in':>10}{'alpha out':>11}{'gap':>8}"]
    records = (*results["runs"].items(), ("penguin (control)", results["control"]["penguin"]))
    for name, runs in records:
        for seed, run in runs.items():
            i = run["steps"].index(step)
            line = f"{name:<18}{seed:>5}{run['loss'][i]:>10.4f}"
            if "alpha_inside" in run:
                inside, outside = run["alpha_inside"][i], run["alpha_outside"][i]
                line += f"{inside:>10.3f}{outside:>11.3f}{outside - inside:>8.3f}"
            lines.append(line)
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Train every model for every seed, print a table, write the JSON and the figure.

    :param argv: command-line arguments (None: ``sys.argv[1:]``).
    :return: the JSON record.
    """
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=Path("results/estimator-check"))
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--n-nodes", type=int, default=3)
    parser.add_argument("--eval-every", type=int, default=50)
    parser.add_argument(
        "--checkpoint", type=int, default=TEST_STEPS, help="also report this step (the unit test's length)"
    )
    parser.add_argument(
        "--estimator-lr-scales",
        type=parse_scales,
        default=[1.0],
        help="comma-separated estimator learning-rate scales; each other than 1 adds a row penguin_lr<scale>",
    )
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    args = parser.parse_args(argv)
    if args.checkpoint % args.eval_every or not 0 < args.checkpoint <= args.steps:
        parser.error("--checkpoint must be an evaluated step: a multiple of --eval-every, at most --steps")
    th.set_num_threads(args.threads)
    argv = sys.argv[1:] if argv is None else argv
    command = shlex.join(["python", "-m", "sb3_penguin.experiments.estimator_check", *argv])

    # The "penguin" row is scale 1; every other scale is a row of its own.
    lr_scales = {lr_row(scale): scale for scale in args.estimator_lr_scales if scale != 1.0}
    rows = (*MODELS, *lr_scales)

    start = time.perf_counter()
    runs: dict[str, dict[str, Any]] = {row: {} for row in rows}
    control: dict[str, dict[str, Any]] = {"penguin": {}}
    for seed in args.seeds:
        for model in MODELS:
            history = train(model, seed, args.steps, args.n_nodes, eval_every=args.eval_every)
            runs[model][str(seed)] = _curves(history, with_alpha=model == "penguin")
        for row, scale in lr_scales.items():
            history = train(
                "penguin",
                seed,
                args.steps,
                args.n_nodes,
                eval_every=args.eval_every,
                estimator_lr_scale=scale,
            )
            runs[row][str(seed)] = _curves(history, with_alpha=True)
        history = train("penguin", seed, args.steps, args.n_nodes, region=False, eval_every=args.eval_every)
        control["penguin"][str(seed)] = _curves(history, with_alpha=True)
    runtime = time.perf_counter() - start

    results: dict[str, Any] = {
        "command": command,
        "task": {
            "n_nodes": args.n_nodes,
            "positions": "uniform in [-1, 1]^2",
            "region": "node 0 at x > 0, y > 0",
            "target_outside": "mean_j (p_j - p_0), j != 0",
            "target_inside": list(REGION_TARGET),
            "control": "target mean_j (p_j - p_0) everywhere",
            "loss": "MSE of u[:, 0] (node 0's output coordinate) against the target",
            "alpha": "GraphOutput.alpha[:, 0], the one alpha every layer uses for node 0",
            "alpha_gap": "mean alpha of node 0 outside the region minus inside",
            "penguin_lr<scale>": "PEnGUiN, the estimator's parameters at scale x learning_rate in Adam",
        },
        "config": {
            "steps": args.steps,
            "seeds": args.seeds,
            "checkpoint": args.checkpoint,
            "learning_rate": LEARNING_RATE,
            "estimator_lr_scales": {"penguin": 1.0, **lr_scales},
            "batch_size": BATCH_SIZE,
            "optimizer": "Adam",
            "eval_size": EVAL_SIZE,
            "eval_seed": EVAL_SEED,
            "eval_every": args.eval_every,
            "network": "build_network defaults (hidden_dim 32, 2 layers)",
            "threads": args.threads,
        },
        "summary": {
            label: {
                **{row: summarize(runs[row], step) for row in rows},
                "penguin_control": summarize(control["penguin"], step),
            }
            for label, step in (("final", args.steps), ("checkpoint", args.checkpoint))
        },
        "runs": runs,
        "control": control,
        "runtime_s": round(runtime, 1),
        "provenance": run_metadata(),
    }
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "estimator_check.json").write_text(json.dumps(results, indent=1) + "\n")
    plot(results, args.out / "estimator_check.png")

    print(f"seeds {args.seeds}, {args.n_nodes} nodes, {runtime:.0f} s")
    for step in sorted({args.checkpoint, args.steps}):
        print(f"\nafter {step} Adam steps (held-out batch of {EVAL_SIZE})")
        print(_table(results, step))
    print(f"\nwrote {args.out / 'estimator_check.json'} and {args.out / 'estimator_check.png'}")
    return results


if __name__ == "__main__":
    main()
