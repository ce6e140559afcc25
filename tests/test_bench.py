"""`make bench` and the env bench run end to end (tiny sizes) and write their results."""

from __future__ import annotations

import json

import pytest

from sb3_penguin.experiments import bench_envs
from sb3_penguin.experiments.bench import main


@pytest.mark.expensive
def test_bench_smoke_writes_every_section(tmp_path, capsys) -> None:
    output = tmp_path / "results.json"
    main(["--smoke", "--threads", "1", "--output", str(output)])
    results = json.loads(output.read_text())
    models = ("penguin", "e2gn2", "egnn", "gnn")
    assert set(results["layers"]["6"]) == {
        *models,
        *(f"{m}+affine" for m in models),
        "penguin@layers",
        "gnn@layers",
        "penguin@torch",
        "gnn@torch",
    }
    assert results["layers"]["6"]["gnn@layers"]["ratio_to_gnn"] == 1.0
    assert set(results["efficiency"]) == {*models, *(f"{m}+affine" for m in models)}
    for name, row in results["efficiency"].items():
        assert row["model_gflop"] > row["recompute_gflop"] >= 0 and 0 < row["fraction_of_gemm"]
        # Per-edge products: the reference form's second Linear (and a gate); affine GNN has none.
        assert (row["recompute_gflop"] > 0) == (name != "gnn+affine")
    assert results["efficiency"]["penguin"]["model_gflop"] > results["efficiency"]["gnn"]["model_gflop"]
    assert results["rollout"]["graphs"] == 24
    assert all(
        results["rollout"][name] > 0 for name in ("PenguinPolicy", "RPPPolicy", "PenguinPolicy@layers")
    )
    assert results["layers"]["6"]["gnn"]["ratio_to_gnn"] == 1.0
    assert results["layers"]["6"]["gnn+affine"]["ratio_to_gnn"] == 1.0
    assert results["envs"]["mpe2_backend"]["supersuit"] > 0
    assert results["envs"]["batched_backend"]["batched"]["8"] > 0
    assert results["ppo"]["ratio_penguin_to_mlp"] > 0
    assert results["highway"]["Roundabout-v0"]["agent_steps_per_s"] > 0
    printed = capsys.readouterr().out
    assert "End-to-end PPO" in printed and "(1.00x)" in printed
    assert "| 6 |" in (tmp_path / "results.md").read_text()
    assert results["ppo"]["seconds_per_update"]["PenguinPolicy/batched"]["train_s_per_update"] > 0
    default, layers = results["profiles"]
    assert abs(sum(default["share"].values()) - 1.0) < 1e-9
    assert set(default["share"]) >= {"network_forward", "network_backward"}
    assert "network_forward" not in layers["share"] and "edge_native" in layers["share"]
    assert results["ppo"]["ratio_penguin_affine_to_mlp"] > 0
    assert {"BlendPolicy/batched", "RPPPolicy/batched", "PenguinPolicy@layers/batched"} <= set(results["ppo"])
    markdown = (tmp_path / "results.md").read_text()
    assert "**Efficiency**" in markdown and "**Rollout inference**" in markdown
    assert "Profile" in printed


def test_env_bench_entry_point_runs(capsys) -> None:
    bench_envs.main(["--seconds", "0.05", "--rounds", "1", "--n-envs", "2"])
    out = capsys.readouterr().out
    assert "agent-steps/s" in out and "ratio:" in out
