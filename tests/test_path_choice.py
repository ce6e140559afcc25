"""The machine's choice between the network kernel and the layers (:mod:`sb3_penguin.path_choice`)."""

from __future__ import annotations

import json

import pytest
import torch as th

from sb3_penguin import edge_kernel, network_kernel, path_choice
from sb3_penguin.networks import build_network
from sb3_penguin.path_choice import LAYERS, NETWORK_KERNEL


@pytest.fixture
def fresh_choice(monkeypatch, tmp_path):
    """No choice made in this process, and its file in ``tmp_path``; yields the timings given."""
    monkeypatch.setattr(network_kernel._Switch, "enabled", None)
    monkeypatch.delenv("SB3_PENGUIN_NETWORK_KERNEL", raising=False)
    monkeypatch.setattr(path_choice, "choice_file", lambda: tmp_path / "choice.json")
    timed: list[dict[str, float]] = []

    def given(seconds: dict[str, float]) -> None:
        def fake() -> dict[str, float]:
            timed.append(seconds)
            return seconds

        monkeypatch.setattr(path_choice, "time_paths", fake)

    given.timed = timed  # type: ignore[attr-defined]
    given.file = tmp_path / "choice.json"  # type: ignore[attr-defined]
    return given


@pytest.mark.parametrize(
    ("seconds", "expected"),
    [
        ({NETWORK_KERNEL: 1.0, LAYERS: 2.0}, NETWORK_KERNEL),
        ({NETWORK_KERNEL: 2.0, LAYERS: 1.0}, LAYERS),
        ({NETWORK_KERNEL: 1.0, LAYERS: 1.0}, NETWORK_KERNEL),
    ],
)
def test_the_faster_path_is_chosen_and_recorded(fresh_choice, seconds, expected) -> None:
    if not edge_kernel.native_available():  # without the library there is nothing to choose
        assert network_kernel.compute_path() == "pytorch"
        return
    fresh_choice(seconds)
    assert network_kernel.network_kernel_on() == (expected == NETWORK_KERNEL)
    assert network_kernel.compute_path() == f"{expected} ({edge_kernel.native_isa()})"
    assert json.loads(fresh_choice.file.read_text())["path"] == expected


def test_the_choice_is_timed_once_and_read_back(fresh_choice) -> None:
    fresh_choice({NETWORK_KERNEL: 2.0, LAYERS: 1.0})
    first = path_choice.choose()
    fresh_choice({NETWORK_KERNEL: 1.0, LAYERS: 2.0})  # a second timing would choose otherwise
    assert path_choice.choose() == first and first["path"] == LAYERS
    assert len(fresh_choice.timed) == 1 and first["threads"] == th.get_num_threads()
    fresh_choice.file.write_text("{not json")  # a damaged file is timed again
    assert path_choice.choose()["path"] == NETWORK_KERNEL and len(fresh_choice.timed) == 2


@pytest.mark.parametrize(("setting", "on"), [("1", True), ("0", False)])
def test_the_environment_fixes_the_path_without_timing(fresh_choice, monkeypatch, setting, on) -> None:
    fresh_choice({NETWORK_KERNEL: 1.0, LAYERS: 2.0} if not on else {NETWORK_KERNEL: 2.0, LAYERS: 1.0})
    monkeypatch.setenv("SB3_PENGUIN_NETWORK_KERNEL", setting)
    assert network_kernel.network_kernel_on() is on and fresh_choice.timed == []


def test_a_bad_environment_setting_names_the_choices(fresh_choice, monkeypatch) -> None:
    monkeypatch.setenv("SB3_PENGUIN_NETWORK_KERNEL", "yes")
    with pytest.raises(
        ValueError, match=r"SB3_PENGUIN_NETWORK_KERNEL must be one of \('auto', '1', '0'\), got 'yes'"
    ):
        network_kernel.network_kernel_on()


def test_use_network_kernel_overrides_the_choice(fresh_choice) -> None:
    fresh_choice({NETWORK_KERNEL: 2.0, LAYERS: 1.0})
    with network_kernel.use_network_kernel(True):
        assert network_kernel.network_kernel_on()
    # After the block, the choice: the layers (or, without the library, nothing to choose).
    assert network_kernel.network_kernel_on() is not edge_kernel.native_available()


def test_timing_both_paths_leaves_the_callers_random_state() -> None:
    state = th.random.get_rng_state()
    seconds = path_choice.time_paths()
    assert th.equal(th.random.get_rng_state(), state)
    assert set(seconds) == {NETWORK_KERNEL, LAYERS} and all(0 < s < 60 for s in seconds.values())
    # Negative control: building the timed networks without forking the state moves it.
    build_network("penguin", 4, 1)
    assert not th.equal(th.random.get_rng_state(), state)


def test_the_timing_runs_under_no_grad() -> None:
    """The first graph network of a process may run under ``no_grad`` (a rollout step, ``predict``);
    the timing's minibatch still runs its backward."""
    with th.no_grad():
        seconds = path_choice.time_paths()
    assert set(seconds) == {NETWORK_KERNEL, LAYERS} and all(0 < s < 60 for s in seconds.values())


def test_a_network_compiled_before_the_choice_is_one_graph(fresh_choice) -> None:
    """The first call may come inside torch.compile: the choice (file, lock, timing) runs
    eagerly at trace time instead of being traced, which would break the graph."""
    fresh_choice({NETWORK_KERNEL: 2.0, LAYERS: 1.0})
    th.manual_seed(0)
    network = build_network("penguin", 4, 1, check_inputs=False)
    graphs = (
        th.randn(8, 6, 2),
        th.randn(8, 6, 1, 2),
        th.nn.functional.one_hot(th.randint(0, 4, (8, 6)), 4).float(),
    )
    compiled = th.compile(lambda *g: network(*g, agent_only=True).u, fullgraph=True, backend="eager")
    with th.no_grad():
        th.testing.assert_close(compiled(*graphs), network(*graphs, agent_only=True).u)
    assert network_kernel.network_kernel_on() is not edge_kernel.native_available()  # the layers won


def test_an_unwritable_choice_file_warns_and_times_in_this_process(
    fresh_choice, monkeypatch, tmp_path
) -> None:
    fresh_choice({NETWORK_KERNEL: 2.0, LAYERS: 1.0})
    monkeypatch.setattr(path_choice, "choice_file", lambda: tmp_path / "missing" / "choice.json")
    with pytest.warns(UserWarning, match="cannot keep the compute path's choice"):
        assert path_choice.choose()["path"] == LAYERS
    assert len(fresh_choice.timed) == 1
