"""Known-answer test of the Equivariance Estimator: a task whose symmetry breaks only in a region.

Node 0's target is ``mean_j (p_j - p_0)`` (equivariant) except where node 0 lies at
``x > 0, y > 0``, where it is the fixed vector (1, 0) (see
:mod:`sb3_penguin.experiments.estimator_check`, which also runs the long version). After a short,
seeded training PEnGUiN's alpha of node 0 must be lower inside the region than outside, and
PEnGUiN must fit the task better than E2GN2 (alpha = 1) and a GNN (alpha = 0); on the control task
(equivariant everywhere) the same measurement must show no gap.

Measured with 3 nodes, batch 256, Adam at lr 3e-4, seeds 0-5, held-out batch of 2048 (outside
minus inside alpha; losses as MSE):

- 300 steps: gap 0.054 to 0.130 (seed 0 lowest), too close to the margin;
- 400 steps: gap 0.074 to 0.140; control gap within +-0.014; PEnGUiN loss 0.080 to 0.088,
  GNN 0.127 to 0.156, E2GN2 0.310;
- at initialisation the gap is a random -0.048 to +0.002 (seed 0: -0.048, the most against the
  effect), so the trained gap is not an accident of the initial weights.

The test runs seed 0, the weakest of the six. PEnGUiN's lead over the GNN is a lead in speed:
the GNN catches up later (2,000 steps, seeds 0-2: PEnGUiN 0.014 to 0.016, GNN 0.011 to 0.022; see
``results/estimator-check``), so more steps do not make that assertion safer.

``estimator_lr_scale`` gives the estimator's parameters their own Adam learning rate. Adam's first
step moves every parameter by about its learning rate, whatever the gradient's size, so at scale
10 the estimator moves 10 times as far in the first step (measured 9.99998) and every other
parameter exactly as far; after 25 steps the ratio is still 9.18 (seed 0), against a required 5.
At scale 1 the two-group optimizer is the single-group one, bit for bit.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import pytest
import torch as th

from sb3_penguin.experiments.estimator_check import (
    LEARNING_RATE,
    Evaluation,
    fit,
    main,
    make_optimizer,
    seeded_network,
    train,
)
from sb3_penguin.networks import GraphNetwork

N_NODES = 3
STEPS = 400
SEED = 0
#: Required gap, outside minus inside mean alpha of node 0: seed 0 measured 0.074 at 400 steps
#: (0.098 at 500), the control 0.014 in absolute value, so the margin sits between the two.
MARGIN = 0.05
#: Adam steps of the learning-rate-scale checks: the first steps, where the scale sets how far
#: the estimator moves.
LR_STEPS = 25


@pytest.fixture(scope="module", autouse=True)
def one_thread() -> Iterator[None]:
    threads = th.get_num_threads()
    th.set_num_threads(1)
    yield
    th.set_num_threads(threads)


@pytest.fixture(scope="module")
def trained() -> dict[str, list[Evaluation]]:
    """Evaluations of every model trained on the region task, from step 0 to :data:`STEPS`."""
    return {model: train(model, SEED, STEPS, N_NODES) for model in ("penguin", "e2gn2", "gnn")}


def alpha_gap(evaluation: Evaluation) -> float:
    """Outside minus inside mean alpha of node 0."""
    return evaluation.alpha_outside - evaluation.alpha_inside


def test_alpha_lower_inside_region(trained: dict[str, list[Evaluation]]) -> None:
    final = trained["penguin"][-1]
    assert final.step == STEPS
    assert final.alpha_inside <= final.alpha_outside - MARGIN, final


def test_fixed_alphas_stay_fixed(trained: dict[str, list[Evaluation]]) -> None:
    # The comparison models have no estimator: their alpha is the constant of their row.
    for model, alpha in (("e2gn2", 1.0), ("gnn", 0.0)):
        final = trained[model][-1]
        assert final.alpha_inside == final.alpha_outside == alpha, (model, final)


def test_penguin_fits_best(trained: dict[str, list[Evaluation]]) -> None:
    losses = {model: history[-1].loss for model, history in trained.items()}
    # Every model learned something, so the comparison is between trained networks.
    for model, history in trained.items():
        assert history[-1].loss < history[0].loss, (model, history[0], history[-1])
    assert losses["penguin"] < losses["gnn"], losses
    assert losses["penguin"] < losses["e2gn2"], losses


def test_control_shows_no_gap() -> None:
    # Equivariant everywhere: the same measurement must not separate inside from outside, so the
    # gap asserted above comes from the region and not from the initial weights.
    history = train("penguin", SEED, STEPS, N_NODES, region=False)
    final = history[-1]
    assert abs(alpha_gap(final)) < MARGIN, final
    # The control task is learnable, and learned: the absent gap is not an untrained network.
    assert final.loss < 0.1 * history[0].loss, (history[0], final)


def split_parameters(net: GraphNetwork) -> tuple[th.Tensor, th.Tensor]:
    """The estimator's parameters and all the others, each flattened into one tensor (copies)."""
    assert net.estimator is not None
    in_estimator = {id(p) for p in net.estimator.parameters()}
    estimator = [p.detach().flatten() for p in net.parameters() if id(p) in in_estimator]
    rest = [p.detach().flatten() for p in net.parameters() if id(p) not in in_estimator]
    return th.cat(estimator), th.cat(rest)


def movement(estimator_lr_scale: float, n_steps: int) -> tuple[float, th.Tensor]:
    """How far the estimator's parameters move in ``n_steps`` (L2), and the other parameters after."""
    net = seeded_network("penguin", SEED)
    estimator_before, _ = split_parameters(net)
    fit(net, make_optimizer(net, estimator_lr_scale=estimator_lr_scale), SEED, n_steps, N_NODES)
    estimator_after, rest_after = split_parameters(net)
    return (estimator_after - estimator_before).norm().item(), rest_after


def test_estimator_lr_scale_first_step() -> None:
    # Same weights, same batch, same gradients: only the estimator's step is scaled.
    slow, rest_slow = movement(1.0, 1)
    fast, rest_fast = movement(10.0, 1)
    assert fast == pytest.approx(10 * slow, rel=1e-3), (slow, fast)
    assert th.equal(rest_slow, rest_fast)


def test_estimator_lr_scale_moves_estimator_further() -> None:
    slow, _ = movement(1.0, LR_STEPS)
    fast, _ = movement(10.0, LR_STEPS)
    assert fast > 5 * slow, (slow, fast)


def test_estimator_lr_scale_one_is_plain_adam() -> None:
    # Negative control: scale 1 must not change a single bit of the single-group run.
    scaled, plain = seeded_network("penguin", SEED), seeded_network("penguin", SEED)
    history = fit(scaled, make_optimizer(scaled, LEARNING_RATE, 1.0), SEED, LR_STEPS, N_NODES, eval_every=5)
    reference = fit(
        plain, th.optim.Adam(plain.parameters(), lr=LEARNING_RATE), SEED, LR_STEPS, N_NODES, eval_every=5
    )
    assert history == reference
    assert all(th.equal(a, b) for a, b in zip(scaled.parameters(), plain.parameters()))
    assert train("penguin", SEED, LR_STEPS, N_NODES, eval_every=5) == reference


def test_estimator_lr_scale_needs_an_estimator() -> None:
    with pytest.raises(ValueError, match="Equivariance Estimator"):
        make_optimizer(seeded_network("gnn", SEED), estimator_lr_scale=10.0)
    for scale in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError, match="finite number > 0"):
            make_optimizer(seeded_network("penguin", SEED), estimator_lr_scale=scale)


def test_estimator_lr_scales_cli(tmp_path: Path) -> None:
    argv = ["--out", str(tmp_path), "--steps", "4", "--seeds", "0", "--eval-every", "2", "--checkpoint", "2"]
    results = main([*argv, "--estimator-lr-scales", "1,10"])
    assert list(results["runs"]) == ["penguin", "e2gn2", "gnn", "penguin_lr10"]
    assert results["config"]["estimator_lr_scales"] == {"penguin": 1.0, "penguin_lr10": 10.0}
    assert "alpha_inside" in results["summary"]["checkpoint"]["penguin_lr10"]
    assert results["runs"]["penguin_lr10"]["0"]["loss"] != results["runs"]["penguin"]["0"]["loss"]
    assert json.loads((tmp_path / "estimator_check.json").read_text())["runs"] == results["runs"]
    assert (tmp_path / "estimator_check.png").stat().st_size > 0
