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
        "penguin@torch",
        "gnn@torch",
    }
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
    assert abs(sum(results["profile"]["share"].values()) - 1.0) < 1e-9
    assert "Profile" in printed


def test_env_bench_entry_point_runs(capsys) -> None:
    bench_envs.main(["--seconds", "0.05", "--rounds", "1", "--n-envs", "2"])
    out = capsys.readouterr().out
    assert "agent-steps/s" in out and "ratio:" in out
