"""Benchmarks behind ``make bench``: layer cost and efficiency, rollout inference, env throughput
and end-to-end PPO throughput.

Every figure is printed next to a baseline measured in the same run, and everything is written
to a JSON file (``bench/results.json`` by default).
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import json
import math
import platform
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch as th

from sb3_penguin import registry
from sb3_penguin.edge_kernel import native_available, use_kernel
from sb3_penguin.experiments.bench_flops import MatmulCounter, count_minibatch, gemm_pass, gflop
from sb3_penguin.experiments.provenance import cpu_model
from sb3_penguin.network_kernel import compute_path, use_network_kernel
from sb3_penguin.networks import build_network

#: The models of the layer benchmarks: the paper's graph models.
MODELS = registry.GRAPH_MODELS


def _minibatch(
    batch: int, n_nodes: int, n_features: int = 4, n_vectors: int = 1
) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
    """Seeded random graphs: positions, vectors and one-hot features."""
    th.manual_seed(0)
    positions = th.randn(batch, n_nodes, 2)
    vectors = th.randn(batch, n_nodes, n_vectors, 2)
    features = th.nn.functional.one_hot(th.randint(0, n_features, (batch, n_nodes)), n_features).float()
    return positions, vectors, features


def _policy_and_value(name: str, n_features: int = 4, n_vectors: int = 1) -> tuple:
    """A model's policy network and its value network (no final coordinates), as in the policies.

    :param name: ``model[+affine][@layers|@torch]``: the model, with the affine edge MLP instead of
        the reference one, and run layer by layer in PyTorch with the native edge kernel
        (``@layers``) or wholly in PyTorch (``@torch``) instead of by the network kernel (see
        :func:`path`).
    """
    model = name.split("@")[0].split("+")[0]
    edge_mlp = "affine" if "+affine" in name else "reference"
    return (
        build_network(model, n_features, n_vectors, edge_mlp=edge_mlp),
        build_network(model, n_features, n_vectors, edge_mlp=edge_mlp, compute_final_coordinates=False),
    )


def _baseline(name: str) -> str:
    """The GNN that ``name``'s ratio is taken against: same edge MLP, same path."""
    return (
        "gnn" + ("+affine" if "+affine" in name else "") + ("@" + name.split("@")[1] if "@" in name else "")
    )


def path(name: str) -> contextlib.AbstractContextManager:
    """The code path a ``...@layers`` or ``...@torch`` name asks for (the network kernel otherwise)."""
    if name.endswith("@torch"):
        return use_kernel("torch")
    return use_network_kernel(not name.endswith("@layers"))


def _forward_backward(policy, value, inputs: tuple[th.Tensor, th.Tensor, th.Tensor]) -> None:
    """PPO's use of the pair: a loss on node 0's coordinates and on node 0's ``h``, then backward."""
    loss = policy(*inputs, agent_only=True).u[:, 0].square().sum()
    (loss + value(*inputs, agent_only=True).h[:, 0].sum()).backward()


def layer_costs_ms(
    n_nodes: int,
    batch: int = 1000,
    models: tuple[str, ...] = MODELS,
    n_features: int = 4,
    n_vectors: int = 1,
    repeats: int = 10,
    warmup: int = 2,
) -> dict[str, float]:
    """Median forward + backward milliseconds of a policy and a value network per model.

    The policy network's loss uses node 0's coordinates and the value network's uses node 0's
    ``h``, as in PPO. The models are timed in turn within each repeat, so that a change in the
    machine's load affects them alike. A name like ``"penguin+affine@torch"`` runs that model with
    the affine edge MLP and wholly in PyTorch (see :func:`_policy_and_value`).
    """
    inputs = _minibatch(batch, n_nodes, n_features, n_vectors)
    networks = {name: _policy_and_value(name, n_features, n_vectors) for name in models}
    times: dict[str, list[float]] = {name: [] for name in models}
    for step in range(warmup + repeats):
        for name, (policy, value) in networks.items():
            with path(name):
                start = time.perf_counter()
                _forward_backward(policy, value, inputs)
                if step >= warmup:
                    times[name].append(time.perf_counter() - start)
    return {model: 1000.0 * sorted(t)[len(t) // 2] for model, t in times.items()}


MATMUL_OPS = frozenset({"aten::mm", "aten::addmm", "aten::bmm", "aten::baddbmm", "aten::mv", "aten::addmv"})
#: Profiler events of the native kernels, by row of :data:`PROFILE_ROWS`: the operators and the
#: autograd nodes around them.
KERNEL_EVENTS = {
    "sb3_penguin::network_forward": "network_forward",
    "GeneratedBackwardFor_sb3_penguin_network_forward_default": "network_forward",
    "sb3_penguin::network_backward": "network_backward",
    "GeneratedBackwardFor_sb3_penguin_network_forward_defaultBackward": "network_backward",
    "sb3_penguin::edge_forward": "edge_native",
    "GeneratedBackwardFor_sb3_penguin_edge_forward_default": "edge_native",
    "sb3_penguin::edge_backward": "edge_native",
    "GeneratedBackwardFor_sb3_penguin_edge_forward_defaultBackward": "edge_native",
}


def profile_layer(model: str = "penguin", n_nodes: int = 6, batch: int = 1000, steps: int = 3) -> dict:
    """Where a policy + value forward and backward spends its time, by kind of tensor and op.

    Self CPU time from ``torch.profiler``, per step: the network kernel's forward and backward
    calls, the edge kernel's, and the PyTorch ops around them, split into edge-sized tensors
    (``B x N x N`` pairs and up) and node-sized ones, and into matmuls and the rest (elementwise
    ops and reductions). ``model`` may name a path (``"penguin@layers"``, see :func:`path`). The
    profiler's own overhead inflates the total over the unprofiled time.
    """
    from torch.profiler import ProfilerActivity, profile

    inputs = _minibatch(batch, n_nodes)
    policy, value = _policy_and_value(model)
    with path(model):
        _forward_backward(policy, value, inputs)
        with profile(activities=[ProfilerActivity.CPU], record_shapes=True) as prof:
            for _ in range(steps):
                _forward_backward(policy, value, inputs)

    def edge_sized(shape: list[int]) -> bool:
        # (B, R, N, ...) pair tensors, or pairs flattened to (B * N * N, ...) for a matmul.
        pairs = len(shape) >= 3 and shape[0] == batch and shape[2] == n_nodes and shape[1] in (1, n_nodes)
        return pairs or (len(shape) >= 1 and shape[0] >= batch * n_nodes * n_nodes)

    times: dict[str, float] = {}
    ops = 0
    for event in prof.key_averages(group_by_input_shape=True):
        if event.key in KERNEL_EVENTS:
            key = KERNEL_EVENTS[event.key]
        elif event.key.startswith("aten::"):
            ops += event.count
            size = "edge" if any(edge_sized(shape) for shape in event.input_shapes if shape) else "node"
            key = f"{size}_{'matmul' if event.key in MATMUL_OPS else 'elementwise'}"
        else:
            continue
        times[key] = times.get(key, 0.0) + event.self_cpu_time_total / 1000.0 / steps
    total = sum(times.values())
    return {
        "model": model,
        "nodes": n_nodes,
        "batch": batch,
        "aten_ops_per_step": ops // steps,
        "self_ms_per_step": {k: times[k] for k in sorted(times)},
        "share": {k: times[k] / total for k in sorted(times)},
    }


PROFILE_ROWS = {
    "network_forward": "network kernel, forward",
    "network_backward": "network kernel, backward",
    "edge_native": "native edge kernel (forward and backward)",
    "edge_elementwise": "edge-sized elementwise ops and reductions",
    "edge_matmul": "edge-sized matmuls",
    "node_elementwise": "node-sized elementwise ops and reductions",
    "node_matmul": "node-sized matmuls",
}


def print_profile(profile: dict) -> dict:
    """Print :func:`profile_layer`'s split and return it."""
    print(
        f"Profile: {profile['model']} policy + value forward + backward, {profile['batch']} graphs of "
        f"{profile['nodes']} nodes, {profile['aten_ops_per_step']} aten ops per step (self CPU ms)"
    )
    for key, label in PROFILE_ROWS.items():
        ms = profile["self_ms_per_step"].get(key, 0.0)
        print(f"  {label:<44} {ms:7.1f} ({100 * profile['share'].get(key, 0.0):4.1f}%)")
    return profile


#: The models timed again with the affine edge MLP (no final SiLU: the second Linear runs per node).
AFFINE_MODELS = tuple(f"{model}+affine" for model in MODELS)
#: The models timed again layer by layer (PyTorch layers, native edge kernel) and wholly in
#: PyTorch, to show what the network kernel and the edge kernel buy.
SLOWER_PATHS = ("penguin@layers", "gnn@layers", "penguin@torch", "gnn@torch")
#: Every column of the layer table.
LAYER_COLUMNS = MODELS + AFFINE_MODELS + SLOWER_PATHS


def bench_layers(node_counts: tuple[int, ...] = (6, 9, 32), batch: int = 1000) -> dict:
    """Layer cost per model, edge MLP and node count, with the ratio to GNN (and two again without the kernel)."""
    results: dict = {"native_kernel": native_available()}
    names = LAYER_COLUMNS
    print(f"Layer cost: forward + backward of policy + value networks, {batch} graphs (ms)")
    print(f"{'nodes':>6} " + " ".join(f"{m:>16}" for m in names))
    for n_nodes in node_counts:
        row = layer_costs_ms(n_nodes, batch, models=names, repeats=10 if n_nodes <= 16 else 4)
        results[str(n_nodes)] = {m: {"ms": row[m], "ratio_to_gnn": row[m] / row[_baseline(m)]} for m in names}
        print(
            f"{n_nodes:>6} "
            + " ".join(f"{row[m]:8.1f} ({results[str(n_nodes)][m]['ratio_to_gnn']:4.2f}x)" for m in names)
        )
    return results


def bench_efficiency(n_nodes: int = 6, batch: int = 1000, rounds: int = 7) -> dict:
    """Achieved GFLOPS of each model's minibatch against ``th.mm`` on the same shapes, in this run.

    The FLOPs are counted on the PyTorch reference path (:func:`~sb3_penguin.experiments.bench_flops.count_minibatch`).
    The minibatch (on the network kernel) and one pass of ``th.mm`` over its shapes are timed in
    turn, ``rounds`` times, and each time is the median: a slow spell of a shared machine then hits
    both alike (timed apart, minutes from each other, the ratio moved past 100%).
    """
    inputs = _minibatch(batch, n_nodes)
    results: dict = {}
    print(f"Efficiency: {batch} graphs of {n_nodes} nodes, matmul GFLOP counted on the PyTorch path")
    for name in MODELS + AFFINE_MODELS:
        policy, value = _policy_and_value(name)

        def loss(policy=policy, value=value) -> th.Tensor:
            return (
                policy(*inputs, agent_only=True).u[:, 0].square().sum()
                + value(*inputs, agent_only=True).h[:, 0].sum()
            )

        counted = count_minibatch(loss)
        gemm_once = gemm_pass(counted["shapes"])
        model_s, gemm_s = [], []
        for step in range(rounds + 1):  # the first round warms up
            with path(name):
                start = time.perf_counter()
                _forward_backward(policy, value, inputs)
                elapsed = time.perf_counter() - start
            start = time.perf_counter()
            gemm_once()
            if step > 0:
                model_s.append(elapsed)
                gemm_s.append(time.perf_counter() - start)
        ms = 1000.0 * sorted(model_s)[len(model_s) // 2]
        achieved = counted["model_gflop"] / (ms / 1000.0)
        gemm = counted["model_gflop"] / sorted(gemm_s)[len(gemm_s) // 2]
        results[name] = {
            "model_gflop": counted["model_gflop"],
            "recompute_gflop": counted["recompute_gflop"],
            "ms": ms,
            "achieved_gflops": achieved,
            "gemm_gflops": gemm,
            "fraction_of_gemm": achieved / gemm,
        }
        print(
            f"  {name:<16} {counted['model_gflop']:5.2f} GFLOP (+{counted['recompute_gflop']:.2f} recomputed) "
            f"in {ms:6.1f} ms = {achieved:6.1f} GFLOPS; th.mm on the same shapes {gemm:6.1f} GFLOPS "
            f"({100 * achieved / gemm:4.1f}%)"
        )
    return results


#: The policies of the rollout and PPO benchmarks, by class name (their SB3 alias): every model with a
#: graph network, the ablations included.
GRAPH_POLICIES = tuple(registry.MODELS[m].policy.rpartition(".")[2] for m in registry.NETWORK_MODELS)


#: The rollout benchmark's baseline: PenguinPolicy's step through SB3's own ``forward``, each network
#: called layer by layer from Python (its estimator, heads and bounds in PyTorch) on the network kernel.
SB3_FORWARD = "PenguinPolicy (SB3's forward)"
#: The rollout benchmark's bound: one pass of ``th.mm`` over the matrix products of PenguinPolicy's
#: step (counted on the PyTorch path), the time the products alone take at ``th.mm``'s rate.
ROLLOUT_GEMM = "th.mm on PenguinPolicy's products"


def bench_rollout(n_envs: int = 8, calls: int = 300, rounds: int = 6) -> dict:
    """Milliseconds of one rollout step's inference (SB3's ``policy(obs)``: actions, values and
    log-probabilities under ``no_grad``) for ``n_envs`` copies x 3 agents of SpreadBias-v0.

    The policies are timed in turn, ``calls / rounds`` steps each per round, so that a slow spell of
    the machine hits them alike; the median step over all rounds is reported. :data:`SB3_FORWARD`
    times PenguinPolicy through SB3's ``ActorCriticPolicy.forward`` instead of the policy's one
    native call per network (``network_inference``), and :data:`ROLLOUT_GEMM` one pass of ``th.mm``
    over the products of PenguinPolicy's step (``products_mflop``, counted on the PyTorch path).
    """
    from stable_baselines3 import PPO
    from stable_baselines3.common.policies import ActorCriticPolicy

    import penguin_envs
    import sb3_penguin  # noqa: F401 - registers the aliases

    env = penguin_envs.make_vec_env("SpreadBias-v0", n_envs=n_envs, seed=0, simulator="batched")
    obs = env.reset()
    assert isinstance(obs, dict)  # graph observations
    names = [*GRAPH_POLICIES, SB3_FORWARD, "PenguinPolicy@layers"]
    steps: dict[str, Callable[[], Any]] = {}
    for name in names:
        policy = "PenguinPolicy" if name == SB3_FORWARD else name.split("@")[0]
        model = PPO(policy, env, seed=0, n_steps=8, batch_size=env.num_envs * 8, verbose=0)
        obs_tensor, _ = model.policy.obs_to_tensor(obs)
        forward = ActorCriticPolicy.forward if name == SB3_FORWARD else type(model.policy).forward
        steps[name] = functools.partial(forward, model.policy, obs_tensor)  # type: ignore[arg-type]  # a graph dict
    counter = MatmulCounter()
    with th.no_grad(), use_kernel("torch"), counter:
        steps["PenguinPolicy"]()
    steps[ROLLOUT_GEMM] = gemm_pass(counter.shapes)
    names.append(ROLLOUT_GEMM)
    times: dict[str, list[float]] = {name: [] for name in names}
    per_round = max(1, calls // rounds)
    with th.no_grad():
        for round_index in range(rounds + 1):  # the first round warms every policy up
            for name, step in steps.items():
                with path(name):
                    for _ in range(per_round):
                        start = time.perf_counter()
                        step()
                        if round_index > 0:
                            times[name].append(time.perf_counter() - start)
    results: dict = {"graphs": env.num_envs, "products_mflop": 1000.0 * gflop(counter.shapes)}
    print(f"Rollout inference: one step of {env.num_envs} graphs (actions + values), ms")
    for name in names:
        results[name] = 1000.0 * sorted(times[name])[len(times[name]) // 2]
        print(f"  {name:<34} {results[name]:6.3f} ms")
    return results


#: Key of the MlpPolicy + SuperSuit baseline in :func:`bench_ppo`'s results.
BASELINE_KEY = "MlpPolicy/supersuit"
#: The paper's MPE PPO hyperparameters as laid out in zoo_configs (8 copies x 3 agents x 83 steps).
PAPER_PPO = {
    "n_steps": 83,
    "batch_size": 996,
    "n_epochs": 10,
    "learning_rate": 3e-4,
    "gamma": 0.99,
    "gae_lambda": 0.95,
    "clip_range": 0.2,
    "max_grad_norm": math.inf,  # as zoo_configs/: the paper's PPO (RLlib) does not clip gradients
}


def ppo_model(policy: str, env, seed: int | None = 0, **kwargs):
    """``PPO(policy, env)`` with the paper's hyperparameters, warmed up by one rollout + update."""
    from stable_baselines3 import PPO

    import sb3_penguin  # noqa: F401 - registers the aliases

    model = PPO(policy, env, seed=seed, verbose=0, **{**PAPER_PPO, **kwargs})
    model.learn(model.n_steps * env.num_envs)
    return model


def timed_learn(model, updates: int) -> dict[str, float]:
    """Agent-steps/s of ``model.learn`` over ``updates`` more rollouts + updates.

    :return: ``agent_steps_per_s`` and the seconds per update spent collecting rollouts and training.
    """
    spent = {"rollout": 0.0, "train": 0.0}
    originals = {"rollout": model.collect_rollouts, "train": model.train}

    def timed(name: str):
        def wrapper(*args, **method_kwargs):
            start = time.perf_counter()
            result = originals[name](*args, **method_kwargs)
            spent[name] += time.perf_counter() - start
            return result

        return wrapper

    model.collect_rollouts, model.train = timed("rollout"), timed("train")
    try:
        steps = model.n_steps * model.env.num_envs * updates
        start = time.perf_counter()
        model.learn(steps, reset_num_timesteps=False)
        elapsed = time.perf_counter() - start
    finally:
        model.collect_rollouts, model.train = originals["rollout"], originals["train"]
    return {
        "agent_steps_per_s": steps / elapsed,
        "rollout_s_per_update": spent["rollout"] / updates,
        "train_s_per_update": spent["train"] / updates,
    }


def _split(timing: dict[str, float]) -> str:
    return f"[rollout {timing['rollout_s_per_update']:.3f} s + train {timing['train_s_per_update']:.3f} s per update]"


def bench_ppo(updates: int = 2, n_envs: int = 8, rounds: int = 3, **kwargs) -> dict:
    """End-to-end PPO: the graph policies on SpreadBias-v0 against MlpPolicy [32, 32] on SuperSuit mpe2.

    Every model is built and warmed up first; then each round times every model in turn and the
    median round per model is reported, so that a slow spell of the machine hits them alike.
    """
    import supersuit as ss

    import penguin_envs
    from penguin_envs.mpe.compat import simple_spread_env

    baseline_env = ss.concat_vec_envs_v1(
        ss.pettingzoo_env_to_vec_env_v1(simple_spread_env.parallel_env(continuous_actions=True)),
        n_envs,
        num_cpus=0,
        base_class="stable_baselines3",
    )
    mlp: dict[str, Any] = {"policy_kwargs": {"net_arch": [32, 32]}}
    # SuperSuit's ConcatVecEnv has no seed(), so PPO(..., seed=0) fails on it (reference.md 5).
    models = {BASELINE_KEY: ppo_model("MlpPolicy", baseline_env, seed=None, **mlp, **kwargs)}
    runs = [(policy, "batched") for policy in GRAPH_POLICIES]
    runs += [("PenguinPolicy+affine", "batched"), ("PenguinPolicy@layers", "batched")]
    runs += [("PenguinPolicy", "mpe2"), ("MultiInputPolicy", "batched")]
    for name, simulator in runs:
        env = penguin_envs.make_vec_env("SpreadBias-v0", n_envs=n_envs, seed=0, simulator=simulator)
        policy = name.split("+")[0].split("@")[0]
        extra: dict[str, Any] = mlp if policy == "MultiInputPolicy" else {}
        if "+affine" in name:
            extra = {"policy_kwargs": {"edge_mlp": "affine"}}
        with path(name):
            models[f"{name}/{simulator}"] = ppo_model(policy, env, **extra, **kwargs)
    timings: dict[str, list[dict[str, float]]] = {key: [] for key in models}
    for _ in range(rounds):
        for key, model in models.items():
            with path(key.split("/")[0]):
                timings[key].append(timed_learn(model, updates))
    median = {
        key: sorted(runs_of_key, key=lambda t: t["agent_steps_per_s"])[len(runs_of_key) // 2]
        for key, runs_of_key in timings.items()
    }
    baseline = median[BASELINE_KEY]["agent_steps_per_s"]
    results: dict = {"mlp_supersuit_simple_spread": baseline, "rounds": rounds, "seconds_per_update": median}
    print(
        f"End-to-end PPO (paper hyperparameters, {n_envs} copies x 3 agents), agent-steps/s, median of {rounds}"
    )
    print(
        f"  MlpPolicy [32, 32] on SuperSuit simple_spread:   {baseline:8.0f} (1.00x)",
        _split(median[BASELINE_KEY]),
    )
    for key in models:
        if key == BASELINE_KEY:
            continue
        policy, simulator = key.split("/")
        rate = median[key]["agent_steps_per_s"]
        results[key] = rate
        print(
            f"  {policy:<22} on SpreadBias-v0 ({simulator:>7}): {rate:8.0f} ({rate / baseline:.2f}x)",
            _split(median[key]),
        )
    results["ratio_penguin_to_mlp"] = results["PenguinPolicy/batched"] / baseline
    results["ratio_penguin_affine_to_mlp"] = results["PenguinPolicy+affine/batched"] / baseline
    return results


def bench_envs(
    n_envs: int = 8, seconds: float = 2.0, rounds: int = 3, batched_copies: tuple[int, ...] = (8, 64, 256)
) -> dict:
    """Env throughput with random actions, against SuperSuit + plain mpe2 and mpe2's parallel_env."""
    from sb3_penguin.experiments.bench_envs import measure, measure_batched

    result = measure("SpreadBias-v0", n_envs, seconds, rounds)
    batched = measure_batched("SpreadBias-v0", batched_copies, seconds / 2, rounds)
    print("Env throughput, random actions (agent-steps/s)")
    rows = [
        (f"SuperSuit + mpe2 simple_spread, {n_envs} copies", result["supersuit"], 1.0),
        (f"make_vec_env('SpreadBias-v0', {n_envs}, 'mpe2')", result["penguin_envs"], result["ratio"]),
        ("mpe2 simple_spread parallel_env", batched["mpe2_parallel_env"], 1.0),
    ]
    rows += [
        (f"make_vec_env('SpreadBias-v0', {copies}, 'batched')", rate, batched["ratio"][copies])
        for copies, rate in batched["batched"].items()
    ]
    for name, rate, ratio in rows:
        print(f"  {name:<48} {rate:10.0f} ({ratio:.2f}x)")
    return {"mpe2_simulator": result, "batched_simulator": batched}


def bench_highway(seconds: float = 10.0, smoke: bool = False) -> dict:
    """Highway throughput: one env, 8 copies in one process and in subprocesses, and PPO with each
    (:mod:`sb3_penguin.experiments.bench_highway`)."""
    from sb3_penguin.experiments import bench_highway

    if smoke:  # Roundabout-v0 only: its slow env is where subprocess envs matter
        return bench_highway.measure(seconds, **bench_highway.SMOKE, env_ids=("Roundabout-v0",))
    return bench_highway.measure(seconds)


def to_markdown(results: dict) -> str:
    """The tables of README's Performance section, from a results dict of :func:`main`."""
    layers, envs, ppo = results["layers"], results["envs"], results["ppo"]
    lines = [
        f"`{results['command']}` ({results['machine']['threads']} torch threads, torch {results['machine']['torch']}"
        # The committed bench files record neither.
        f"; CPU: {results['machine'].get('cpu', 'not recorded')}, {results['machine'].get('compute_path', 'path not recorded')}).",
        "",
        "**Layer cost**: forward + backward of a policy and a value network on one minibatch, ms (ratio to GNN",
        "on the same path), by the network kernel: the reference edge MLP (EGNN's, the default), then the affine",
        "one; then reference-form networks run layer by layer in PyTorch with the native edge kernel, and",
        "wholly in PyTorch"
        + ("" if layers.get("native_kernel") else " (**the native library was unavailable in this run**)")
        + ":",
        "",
        "| nodes | PEnGUiN | E2GN2 | EGNN | GNN | PEnGUiN, affine | E2GN2, affine | EGNN, affine | GNN, affine "
        "| PEnGUiN, PyTorch layers | GNN, PyTorch layers | PEnGUiN, all PyTorch | GNN, all PyTorch |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for nodes, row in layers.items():
        if not isinstance(row, dict):
            continue
        cells = " | ".join(f"{row[m]['ms']:.1f} ({row[m]['ratio_to_gnn']:.2f}x)" for m in LAYER_COLUMNS)
        lines.append(f"| {nodes} | {cells} |")
    efficiency = results["efficiency"]
    lines += [
        "",
        "**Efficiency** of the 6-node minibatch: its matrix-product FLOPs, counted on the PyTorch path",
        "(forward and backward; the native backward also recomputes the edge MLP's forward products, shown",
        "apart), over the network kernel's time, against `th.mm` on exactly the same shapes, the two timed",
        "in turn (the medians of 7 rounds):",
        "",
        "| model | GFLOP | recomputed GFLOP | ms | achieved GFLOPS | th.mm GFLOPS, same shapes | share |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, row in efficiency.items():
        lines.append(
            f"| {name} | {row['model_gflop']:.2f} | {row['recompute_gflop']:.2f} | {row['ms']:.1f} "
            f"| {row['achieved_gflops']:.1f} | {row['gemm_gflops']:.1f} | {100 * row['fraction_of_gemm']:.0f}% |"
        )
    rollout = results["rollout"]
    lines += [
        "",
        f"**Rollout inference**: one step of {rollout['graphs']} graphs (SB3's `policy(obs)`: actions, values "
        "and log-probabilities, under `no_grad`), ms:",
        "",
        "| policy | ms |",
        "|---|---|",
    ]
    lines += [
        f"| `{name}` | {ms:.3f} |" for name, ms in rollout.items() if name not in ("graphs", "products_mflop")
    ]
    lines += [
        "",
        f"The products of PenguinPolicy's step (counted on the PyTorch path) are {rollout['products_mflop']:.1f}"
        f" MFLOP; `{ROLLOUT_GEMM}` is one pass of `th.mm` over them.",
    ]
    mpe2, batched = envs["mpe2_simulator"], envs["batched_simulator"]
    lines += [
        "",
        "**Env throughput**, random actions:",
        "",
        "| env | agent-steps/s | ratio |",
        "|---|---|---|",
    ]
    lines.append(
        f"| SuperSuit + mpe2 simple_spread, 8 copies (baseline) | {mpe2['supersuit']:,.0f} | 1.00x |"
    )
    lines.append(
        f"| `make_vec_env('SpreadBias-v0', 8, simulator='mpe2')` | {mpe2['penguin_envs']:,.0f} | {mpe2['ratio']:.2f}x |"
    )
    lines.append(
        f"| mpe2 `simple_spread_env.parallel_env` (baseline) | {batched['mpe2_parallel_env']:,.0f} | 1.00x |"
    )
    for copies, rate in batched["batched"].items():
        lines.append(
            f"| `make_vec_env('SpreadBias-v0', {copies}, simulator='batched')` | {rate:,.0f} | {batched['ratio'][copies]:.1f}x |"
        )
    if "highway" in results:
        from sb3_penguin.experiments.bench_highway import to_markdown as highway_rows

        lines += [
            "",
            "**Highway throughput** (2 controlled vehicles):",
            "",
            *highway_rows(results["highway"]),
        ]
    base = ppo["mlp_supersuit_simple_spread"]
    seconds = ppo["seconds_per_update"]

    def split(key: str) -> str:
        return f"{seconds[key]['rollout_s_per_update']:.2f} | {seconds[key]['train_s_per_update']:.2f}"

    lines += [
        "",
        "**End-to-end PPO**, the paper's hyperparameters (8 copies x 3 agents x 83 steps, minibatch 996, "
        f"10 epochs), the median of {ppo.get('rounds', 1)} interleaved rounds, with the seconds of one update "
        "spent collecting the rollout and training on it:",
        "",
        "| policy | env | agent-steps/s | ratio | rollout s | train s |",
        "|---|---|---|---|---|---|",
        f"| SB3 `MlpPolicy` [32, 32] (baseline) | SuperSuit mpe2 simple_spread | {base:,.0f} | 1.00x "
        f"| {split(BASELINE_KEY)} |",
    ]
    for key, rate in ppo.items():
        if key in seconds:
            policy, simulator = key.split("/")
            lines.append(
                f"| `{policy}` | SpreadBias-v0 ({simulator}) | {rate:,.0f} | {rate / base:.2f}x | {split(key)} |"
            )
    for profile in results["profiles"]:
        lines += [
            "",
            f"**Profile** of one `{profile['model']}` minibatch (policy + value, forward + backward, "
            f"{profile['batch']} graphs of {profile['nodes']} nodes; {profile['aten_ops_per_step']} aten ops), "
            "self CPU time under `torch.profiler`:",
            "",
            "| where | ms | share |",
            "|---|---|---|",
        ]
        for key, label in PROFILE_ROWS.items():
            if key in profile["self_ms_per_step"]:
                lines.append(
                    f"| {label} | {profile['self_ms_per_step'][key]:.1f} | {100 * profile['share'][key]:.0f}% |"
                )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> None:
    """Run the benchmarks and write the JSON results."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--threads", type=int, default=2, help="torch threads (set deliberately)")
    parser.add_argument("--nodes", type=int, nargs="+", default=[6, 9, 32])
    parser.add_argument("--batch", type=int, default=1000, help="graphs per layer-cost minibatch")
    parser.add_argument("--ppo-updates", type=int, default=2, help="timed PPO updates per policy and round")
    parser.add_argument("--ppo-rounds", type=int, default=3, help="rounds of PPO timing (the median is kept)")
    parser.add_argument("--env-seconds", type=float, default=2.0, help="length of one env-throughput round")
    parser.add_argument("--smoke", action="store_true", help="tiny sizes, to check that the benchmark runs")
    parser.add_argument("--output", type=Path, default=Path("bench/results.json"))
    args = parser.parse_args(argv)
    th.set_num_threads(args.threads)
    if args.smoke:
        args.nodes, args.batch, args.ppo_updates, args.env_seconds = [6], 20, 1, 0.1
    results: dict[str, Any] = {
        "command": "python -m sb3_penguin.experiments.bench "
        + " ".join(argv if argv is not None else sys.argv[1:]),
        "machine": {
            "platform": platform.platform(),
            "cpu": cpu_model(),
            "compute_path": compute_path(),
            "torch": str(th.__version__),
            "threads": args.threads,
        },
        # Rollouts first: after the 32-node minibatches of the layer table, the same process timed
        # them up to 1.7x slower (glibc's heap after the large tensors), which no training run sees.
        "rollout": bench_rollout(calls=20 if args.smoke else 300),
        "layers": bench_layers(tuple(args.nodes), args.batch),
        "envs": bench_envs(
            seconds=args.env_seconds,
            rounds=1 if args.smoke else 3,
            batched_copies=(8,) if args.smoke else (8, 64, 256),
        ),
        "highway": bench_highway(0.5 if args.smoke else 10.0, smoke=args.smoke),
        "ppo": bench_ppo(
            args.ppo_updates,
            rounds=1 if args.smoke else args.ppo_rounds,
            **({"n_steps": 4, "batch_size": 48, "n_epochs": 1} if args.smoke else {}),
        ),
        "profiles": [
            print_profile(profile_layer(model, batch=args.batch, steps=1 if args.smoke else 3))
            for model in ("penguin", "penguin@layers")
        ],
    }
    results["efficiency"] = bench_efficiency(args.nodes[0], args.batch, rounds=1 if args.smoke else 7)
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(json.dumps(results, indent=2))
    args.output.with_suffix(".md").write_text(to_markdown(results))
    print(f"wrote {args.output} and {args.output.with_suffix('.md')}")


if __name__ == "__main__":
    main()
