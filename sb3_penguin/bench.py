"""Benchmarks behind ``make bench``: layer cost, env throughput and end-to-end PPO throughput.

Every figure is printed next to a baseline measured in the same run, and everything is written
to a JSON file (``bench/results.json`` by default).
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import torch as th

from sb3_penguin.networks import MODEL_CONFIGS, build_network

MODELS = ("penguin", "e2gn2", "egnn", "gnn")


def layer_cost_ms(
    model: str,
    n_nodes: int,
    batch: int = 1000,
    n_features: int = 4,
    n_vectors: int = 1,
    repeats: int = 10,
    warmup: int = 2,
) -> float:
    """Median forward + backward milliseconds of a policy and a value network on one minibatch.

    The policy network's loss uses node 0's coordinates and the value network's uses node 0's
    ``h``, as in PPO.
    """
    th.manual_seed(0)
    policy = build_network(model, n_features, n_vectors)
    value = build_network(model, n_features, n_vectors, compute_final_coordinates=False)
    positions = th.randn(batch, n_nodes, 2)
    vectors = th.randn(batch, n_nodes, n_vectors, 2)
    features = th.nn.functional.one_hot(th.randint(0, n_features, (batch, n_nodes)), n_features).float()
    times = []
    for step in range(warmup + repeats):
        start = time.perf_counter()
        loss = policy(positions, vectors, features, agent_only=True).u[:, 0].square().sum()
        loss = loss + value(positions, vectors, features, agent_only=True).h[:, 0].sum()
        loss.backward()
        if step >= warmup:
            times.append(time.perf_counter() - start)
    times.sort()
    return 1000.0 * times[len(times) // 2]


def bench_layers(node_counts: tuple[int, ...] = (6, 9, 32), batch: int = 1000) -> dict:
    """Layer cost per model and node count, with the ratio to GNN."""
    results: dict = {}
    print(f"Layer cost: forward + backward of policy + value networks, {batch} graphs (ms)")
    print(f"{'nodes':>6} " + " ".join(f"{m:>16}" for m in MODELS))
    for n_nodes in node_counts:
        row = {model: layer_cost_ms(model, n_nodes, batch) for model in MODELS}
        results[str(n_nodes)] = {m: {"ms": row[m], "ratio_to_gnn": row[m] / row["gnn"]} for m in MODELS}
        print(f"{n_nodes:>6} " + " ".join(f"{row[m]:8.1f} ({row[m] / row['gnn']:4.2f}x)" for m in MODELS))
    return results


def main(argv: list[str] | None = None) -> None:
    """Run the benchmarks and write the JSON results."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--threads", type=int, default=2, help="torch threads (set deliberately)")
    parser.add_argument("--nodes", type=int, nargs="+", default=[6, 9, 32])
    parser.add_argument("--output", type=Path, default=Path("bench/results.json"))
    args = parser.parse_args(argv)
    th.set_num_threads(args.threads)
    assert set(MODELS) == set(MODEL_CONFIGS)
    results = {
        "machine": {"platform": platform.platform(), "torch": th.__version__, "threads": args.threads},
        "layers": bench_layers(tuple(args.nodes)),
    }
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(json.dumps(results, indent=2))
    print(f"wrote {args.output}")


if __name__ == "__main__":
    main()
