"""`make bench` and the env bench run end to end (tiny sizes) and write their results."""

from __future__ import annotations

import json

import pytest

from sb3_penguin.experiments import bench_envs, bench_highway
from sb3_penguin.experiments.bench import ROLLOUT_GEMM, SB3_FORWARD, main
from sb3_penguin.experiments.provenance import cpu_model
from sb3_penguin.network_kernel import compute_path


@pytest.mark.expensive
def test_bench_smoke_writes_every_section(tmp_path, capsys) -> None:
    output = tmp_path / "results.json"
    main(["--smoke", "--threads", "1", "--output", str(output)])
    results = json.loads(output.read_text())
    # The machine a reader needs to weigh the figures: its CPU and the path the networks took.
    assert results["machine"]["cpu"] == cpu_model()
    assert results["machine"]["compute_path"] == compute_path()
    assert f"CPU: {cpu_model()}, {compute_path()}" in output.with_suffix(".md").read_text()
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
        results["rollout"][name] > 0
        for name in ("PenguinPolicy", "RPPPolicy", "PenguinPolicy@layers", SB3_FORWARD, ROLLOUT_GEMM)
    )
    assert 1.0 < results["rollout"]["products_mflop"] < 1000.0
    assert results["layers"]["6"]["gnn"]["ratio_to_gnn"] == 1.0
    assert results["layers"]["6"]["gnn+affine"]["ratio_to_gnn"] == 1.0
    assert results["envs"]["mpe2_simulator"]["supersuit"] > 0
    assert results["envs"]["batched_simulator"]["batched"]["8"] > 0
    assert results["ppo"]["ratio_penguin_to_mlp"] > 0
    roundabout = results["highway"]["Roundabout-v0"]
    assert roundabout["agent_steps_per_s"] > 0
    assert (
        set(roundabout["vec_env_steps_per_s"])
        == set(roundabout["ppo_agent_steps_per_s"])
        == {"dummy", "subproc"}
    )
    assert all(
        rate > 0
        for rate in (
            *roundabout["vec_env_steps_per_s"].values(),
            *roundabout["ppo_agent_steps_per_s"].values(),
        )
    )
    assert (
        "| `Roundabout-v0` | PPO PEnGUiN, `subproc`, one torch thread |"
        in (tmp_path / "results.md").read_text()
    )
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


def test_highway_bench_writes_its_results(tmp_path, monkeypatch) -> None:
    row = {
        "env_steps_per_s": 40.0,
        "agent_steps_per_s": 80.0,
        "upstream_roundabout-v0_env_steps_per_s": 30.0,
        "n_envs": 8,
        "vec_env_steps_per_s": {"dummy": 39.0, "subproc": 70.0},
        "ppo_agent_steps_per_s": {"dummy": 77.0, "subproc": 120.0},
    }
    monkeypatch.setattr(bench_highway, "measure", lambda *args, **kwargs: {"Roundabout-v0": row})
    output = tmp_path / "highway.json"
    bench_highway.main(["--seconds", "1", "--output", str(output)])
    written = json.loads(output.read_text())
    assert written == {
        "command": f"python -m sb3_penguin.experiments.bench_highway --seconds 1 --output {output}",
        "highway": {"Roundabout-v0": row},
    }
    markdown = output.with_suffix(".md").read_text()
    assert "| `Roundabout-v0` | 8 copies, `subproc`, random actions | 70.0 | 140.0 |" in markdown
    assert "| `roundabout-v0` (upstream, 1 vehicle) | one env, random actions | 30.0 | - |" in markdown


def test_highway_bench_names_a_bad_vec_env() -> None:
    with pytest.raises(ValueError, match=r"vec_env must be one of \('dummy', 'subproc'\), got 'threads'"):
        bench_highway.vec_env_steps_per_second("Roundabout-v0", "threads", 0.1)
