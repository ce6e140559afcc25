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
"""

from __future__ import annotations

from collections.abc import Iterator

import pytest
import torch as th

from sb3_penguin.experiments.estimator_check import Evaluation, train

N_NODES = 3
STEPS = 400
SEED = 0
#: Required gap, outside minus inside mean alpha of node 0: seed 0 measured 0.074 at 400 steps
#: (0.098 at 500), the control 0.014 in absolute value, so the margin sits between the two.
MARGIN = 0.05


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
