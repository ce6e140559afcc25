"""Symmetry and correctness tests for the graph layers and networks (float64, tolerance 1e-9)."""

from __future__ import annotations

import pytest
import torch as th
from conftest import TOL

from penguin_envs.mpe.asymmetries import safety_region_score
from sb3_penguin.equivariance import assert_equivariant, equivariance_error, o2_samples, random_o2
from sb3_penguin.layers import PartiallyEquivariantLayer, edge_mlp_of_state_dict
from sb3_penguin.networks import (
    MODEL_CONFIGS,
    GraphNetwork,
    build_network,
    network_config,
)

N_FEATURES = 4
N_VECTORS = 1


def make_graph(batch: int = 5, nodes: int = 6, seed: int = 0, n_vectors: int = N_VECTORS, dtype=th.float64):
    generator = th.Generator().manual_seed(seed)
    positions = 2 * th.rand(batch, nodes, 2, generator=generator, dtype=dtype) - 1
    vectors = th.randn(batch, nodes, n_vectors, 2, generator=generator, dtype=dtype)
    types = th.randint(0, N_FEATURES, (batch, nodes), generator=generator)
    features = th.nn.functional.one_hot(types, N_FEATURES).to(dtype)
    return positions, vectors, features


def network(model: str, seed: int = 0, **kwargs) -> GraphNetwork:
    th.manual_seed(seed)
    net = build_network(model, N_FEATURES, N_VECTORS, **kwargs).double()
    # Break the tiny EGNN-style init of phi_u so coordinate errors are not hidden by small weights.
    for name, param in net.named_parameters():
        if "phi_u_out" in name:
            th.nn.init.normal_(param, std=0.3)
    return net


def outputs(net: GraphNetwork):
    def func(positions, vectors, features, node_mask=None):
        out = net(positions, vectors, features, node_mask)
        return out.u, out.h

    return func


def ones_score(positions: th.Tensor, features: th.Tensor) -> th.Tensor:
    return th.ones(positions.shape[:2], dtype=positions.dtype)


def zeros_score(positions: th.Tensor, features: th.Tensor) -> th.Tensor:
    return th.zeros(positions.shape[:2], dtype=positions.dtype)


# --- O(2) equivariance ------------------------------------------------------------------------


@pytest.mark.parametrize("model", ["e2gn2", "egnn"])
@pytest.mark.parametrize("n_layers", [1, 2, 3])
@pytest.mark.parametrize("reflection", [False, True])
def test_equivariant_models_are_o2_equivariant(model: str, n_layers: int, reflection: bool) -> None:
    net = network(model, n_layers=n_layers)
    positions, vectors, features = make_graph(seed=n_layers)
    generator = th.Generator().manual_seed(10 + n_layers)
    matrices = [random_o2(generator, reflection=reflection) for _ in range(4)]
    errors = equivariance_error(
        outputs(net),
        (positions, vectors, features),
        ("vector", "vector", "scalar"),
        ("vector", "scalar"),
        matrices,
    )
    assert (errors < TOL).all(), errors
    # The outputs are not trivially zero or constant: the test can see a break.
    assert net(positions, vectors, features).u.abs().max() > 1e-2


@pytest.mark.parametrize("model", ["e2gn2", "egnn", "penguin"])
def test_velocity_channel_enters_the_coordinates(model: str) -> None:
    net = network(model, symmetry_score=1.0) if model == "penguin" else network(model)
    positions, vectors, features = make_graph()
    moved = net(positions, 2 * vectors + 1, features).u
    assert (moved - net(positions, vectors, features).u).abs().max() > 1e-3


def test_egnn_is_translation_equivariant_and_e2gn2_is_not() -> None:
    positions, vectors, features = make_graph()
    shift = th.tensor([0.7, -1.3], dtype=th.float64)
    for model, should_hold in (("egnn", True), ("e2gn2", False)):
        net = network(model)
        base = net(positions, vectors, features)
        moved = net(positions + shift, vectors, features)
        u_error = (moved.u - (base.u + shift)).abs().max()
        h_error = (moved.h - base.h).abs().max()
        if should_hold:
            assert u_error < TOL and h_error < TOL
        else:
            assert u_error > 1e-3


@pytest.mark.parametrize("model", ["gnn", "penguin"])
def test_non_equivariant_models_break_o2(model: str) -> None:
    net = network(model)
    with pytest.raises(AssertionError, match="not equivariant"):
        assert_equivariant(
            outputs(net), make_graph(), ("vector", "vector", "scalar"), ("vector", "scalar"), n_samples=4
        )


def test_assert_equivariant_passes_for_e2gn2_with_reflections_and_rotations() -> None:
    matrices = o2_samples(6)
    assert {round(float(th.linalg.det(g))) for g in matrices} == {-1, 1}
    errors = assert_equivariant(
        outputs(network("e2gn2")),
        make_graph(),
        ("vector", "vector", "scalar"),
        ("vector", "scalar"),
        n_samples=6,
    )
    assert errors.shape == (2,)


# --- the symmetry score alpha ----------------------------------------------------------------


def equivariant_parameters(net: GraphNetwork) -> list[tuple[str, th.nn.Parameter]]:
    branch = ("phi_m", "phi_u", "phi_e", "phi_v")
    return [(name, p) for name, p in net.named_parameters() if any(b in name for b in branch)]


@pytest.mark.parametrize("n_layers", [1, 2])
def test_alpha_zero_gives_zero_gradient_to_equivariant_branch(n_layers: int) -> None:
    positions, vectors, features = make_graph()
    for score, expect_zero in ((zeros_score, True), (ones_score, False)):
        net = network("penguin", symmetry_score=score, n_layers=n_layers)
        params = equivariant_parameters(net)
        assert params
        out = net(positions, vectors, features)
        for tensor in (out.h, out.u):
            grads = th.autograd.grad(
                (tensor * th.randn_like(tensor)).sum(),
                [p for _, p in params],
                retain_graph=True,
                allow_unused=True,
            )
            total = sum(float(g.abs().sum()) for g in grads if g is not None)
            if expect_zero:
                assert total == 0.0
            else:
                assert total > 0.0
    # alpha = 0 is not equivariant on generic inputs, alpha = 1 is: the check discriminates.
    reps = (("vector", "vector", "scalar"), ("vector", "scalar"))
    err_zero = equivariance_error(
        outputs(network("penguin", symmetry_score=zeros_score)), make_graph(), *reps, o2_samples(4)
    )
    err_one = equivariance_error(
        outputs(network("penguin", symmetry_score=ones_score)), make_graph(), *reps, o2_samples(4)
    )
    assert err_zero.min() > 1e-3 and err_one.max() < TOL


@pytest.mark.parametrize("n_layers", [1, 2, 3])
def test_theorem_1_alpha_one_reproduces_e2gn2_bit_for_bit(n_layers: int) -> None:
    positions, vectors, features = make_graph(seed=3)
    e2gn2 = network("e2gn2", seed=1, n_layers=n_layers)
    reference = e2gn2(positions, vectors, features)

    constant = network("penguin", seed=2, n_layers=n_layers, symmetry_score=1.0)
    constant.load_state_dict(e2gn2.state_dict())
    general = network("penguin", seed=2, n_layers=n_layers, symmetry_score=ones_score)
    missing, unexpected = general.load_state_dict(e2gn2.state_dict(), strict=False)
    assert not unexpected
    assert missing and all("phi_n." in key or "phi_h_coord" in key for key in missing)
    for net in (constant, general):
        out = net(positions, vectors, features)
        assert th.equal(out.u, reference.u) and th.equal(out.h, reference.h)


def test_alpha_zero_reproduces_gnn_bit_for_bit() -> None:
    positions, vectors, features = make_graph(seed=4)
    gnn = network("gnn", seed=1)
    general = network("penguin", seed=2, symmetry_score=zeros_score)
    missing, unexpected = general.load_state_dict(gnn.state_dict(), strict=False)
    assert not unexpected and missing
    ref, out = gnn(positions, vectors, features), general(positions, vectors, features)
    assert th.equal(out.u, ref.u) and th.equal(out.h, ref.h)


def test_learned_alpha_is_in_open_interval_and_depends_on_position_and_type() -> None:
    net = network("penguin")
    positions, vectors, features = make_graph(batch=50)
    alpha = net(positions, vectors, features).alpha
    assert alpha.shape == positions.shape[:2]
    assert (alpha > 0).all() and (alpha < 1).all()
    assert (net(positions + 0.5, vectors, features).alpha - alpha).abs().max() > 1e-4
    assert (net(positions, vectors, features.roll(1, dims=-1)).alpha - alpha).abs().max() > 1e-4
    # alpha does not depend on velocities: the estimator sees only type and position.
    assert th.equal(net(positions, 3 * vectors, features).alpha, alpha)


def test_learned_alpha_stays_strictly_inside_zero_one_when_saturated() -> None:
    net = network("penguin").float()
    with th.no_grad():
        net.estimator.net[-1].bias.fill_(1e4)
    positions, vectors, features = make_graph(dtype=th.float32)
    alpha = net(positions, vectors, features).alpha
    assert (alpha < 1).all()
    with th.no_grad():
        net.estimator.net[-1].bias.fill_(-1e4)
    assert (net(positions, vectors, features).alpha > 0).all()


def test_gradients_reach_the_estimator() -> None:
    net = network("penguin")
    out = net(*make_graph())
    out.u.sum().backward()
    grads = [p.grad for p in net.estimator.parameters()]
    assert all(g is not None for g in grads) and sum(float(g.abs().sum()) for g in grads) > 0


def test_hand_designed_region_alpha_is_exactly_zero_inside_and_one_outside() -> None:
    net = network("penguin", symmetry_score=lambda x, h: 1.0 - ((x[..., 0] > 0) & (x[..., 1] > 0)).double())
    positions, vectors, features = make_graph(batch=40)
    alpha = net(positions, vectors, features).alpha
    inside = (positions[..., 0] > 0) & (positions[..., 1] > 0)
    assert inside.any() and (~inside).any()
    assert (alpha[inside] == 0).all() and (alpha[~inside] == 1).all()
    assert th.equal(safety_region_score(positions, features), alpha)


# --- permutations and masks -------------------------------------------------------------------


@pytest.mark.parametrize("model", sorted(MODEL_CONFIGS))
def test_permutation_equivariance(model: str) -> None:
    net = network(model)
    positions, vectors, features = make_graph()
    perm = th.randperm(positions.shape[1], generator=th.Generator().manual_seed(5))
    base = net(positions, vectors, features)
    moved = net(positions[:, perm], vectors[:, perm], features[:, perm])
    assert (moved.u - base.u[:, perm]).abs().max() < TOL
    assert (moved.h - base.h[:, perm]).abs().max() < TOL
    assert (moved.alpha - base.alpha[:, perm]).abs().max() < TOL


@pytest.mark.parametrize("model", sorted(MODEL_CONFIGS))
@pytest.mark.parametrize("n_padding", [1, 3])
def test_masked_nodes_do_not_change_real_nodes(model: str, n_padding: int) -> None:
    net = network(model)
    positions, vectors, features = make_graph(nodes=5)
    pad_pos, pad_vec, pad_feat = make_graph(nodes=n_padding, seed=9)
    padded = (
        th.cat([positions, 10 * pad_pos], 1),
        th.cat([vectors, pad_vec], 1),
        th.cat([features, pad_feat], 1),
    )
    node_mask = th.cat([th.ones(5, 5), th.zeros(5, n_padding)], 1).double()
    base = net(positions, vectors, features)
    out = net(*padded, node_mask)
    assert (out.u[:, :5] - base.u).abs().max() < TOL
    assert (out.h[:, :5] - base.h).abs().max() < TOL
    # Without the mask the padding does change them: the check can fail.
    unmasked = net(*padded)
    assert (unmasked.h[:, :5] - base.h).abs().max() > 1e-4


# --- configurations ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("model", "has_eq", "has_neq", "has_gate", "has_estimator"),
    [
        ("penguin", True, True, True, True),
        ("e2gn2", True, False, True, False),
        ("egnn", True, False, False, False),
        ("gnn", False, True, False, False),
    ],
)
def test_model_configs_build_only_the_branches_they_use(
    model, has_eq, has_neq, has_gate, has_estimator
) -> None:
    names = [name for name, _ in network(model).named_parameters()]
    assert any("phi_m" in n for n in names) == has_eq
    assert any("phi_n" in n for n in names) == has_neq
    assert any("phi_e" in n for n in names) == has_gate
    assert any(n.startswith("estimator") for n in names) == has_estimator


def test_model_configs_are_each_models_alpha_and_only_non_default_coordinate_updates() -> None:
    assert MODEL_CONFIGS == {
        "penguin": {"symmetry_score": "learned"},
        "e2gn2": {"symmetry_score": 1.0},
        "egnn": {"symmetry_score": 1.0, "coordinate_update": "egnn"},
        "gnn": {"symmetry_score": 0.0},
        "blend": {"symmetry_score": 0.5},
        "rpp": {"symmetry_score": 0.5},
    }
    assert network_config("gnn") == {
        "hidden_dim": 32,
        "n_layers": 2,
        "coordinate_update": "e2gn2",
        "edge_mlp": "reference",
        "symmetry_score": 0.0,
    }
    # None keeps the model's value: the policies pass their unset overrides as None.
    assert network_config("egnn", symmetry_score=None, coordinate_update=None, n_layers=3) == {
        "hidden_dim": 32,
        "n_layers": 3,
        "coordinate_update": "egnn",
        "edge_mlp": "reference",
        "symmetry_score": 1.0,
    }


@pytest.mark.parametrize(
    ("symmetry_score", "has_eq", "has_neq"),
    [
        (1.0, True, False),
        (1, True, False),
        (0.0, False, True),
        (0, False, True),
        (0.5, True, True),
        (1e-9, True, True),
        ("learned", True, True),
        (ones_score, True, True),
        (zeros_score, True, True),
        (th.ones(5, 6, 1), True, True),
        (th.zeros(5, 6, 1), True, True),
    ],
)
def test_layer_branches_follow_from_the_symmetry_score_alone(symmetry_score, has_eq, has_neq) -> None:
    layer = PartiallyEquivariantLayer(16, N_VECTORS, symmetry_score=symmetry_score)
    assert layer.has_equivariant_branch == has_eq and layer.has_non_equivariant_branch == has_neq
    names = [name for name, _ in layer.named_parameters()]
    assert any(n.startswith(("phi_m.", "phi_u_", "phi_e.", "phi_v.")) for n in names) == has_eq
    assert any(n.startswith(("phi_n.", "phi_h_coord.")) for n in names) == has_neq
    # The symmetry score the layer is built for is no parameter or buffer: the state dict is unchanged.
    assert not any("symmetry" in n or "score" in n for n in layer.state_dict())


def test_a_constant_alpha_strictly_between_zero_and_one_mixes_both_branches() -> None:
    net = network("penguin", symmetry_score=0.5)
    graph = make_graph()
    half = net(*graph)
    assert (half.alpha == 0.5).all()
    zero, one = net(*graph, alpha=0.0), net(*graph, alpha=1.0)
    assert (half.h - zero.h).abs().max() > 1e-4 and (half.h - one.h).abs().max() > 1e-4
    assert (half.u - zero.u).abs().max() > 1e-4 and (half.u - one.u).abs().max() > 1e-4
    tensor = net(*graph, alpha=th.full(graph[0].shape[:2], 0.5, dtype=th.float64))
    assert (tensor.h - half.h).abs().max() < 1e-12 and (tensor.u - half.u).abs().max() < 1e-12


def layer_inputs(batch: int = 5, nodes: int = 6, hidden_dim: int = 32):
    generator = th.Generator().manual_seed(7)
    h = th.randn(batch, nodes, hidden_dim, generator=generator, dtype=th.float64)
    positions, vectors, _ = make_graph(batch, nodes)
    return h, positions, vectors


GNN_ONLY = r"this layer has only the non-equivariant \(GNN\) branch \(it was built for symmetry_score=0\), "
EQ_ONLY = r"this layer has only the equivariant branch \(it was built for symmetry_score=1\), "
REMEDY = (
    r"; for any other alpha build it with symmetry_score='learned', a callable or a float strictly "
    r"between 0 and 1, which builds both branches"
)


def half_but_one(value: float) -> th.Tensor:
    alpha = th.full((5, 6, 1), value, dtype=th.float64)
    alpha[0, 0] = 0.5
    return alpha


@pytest.mark.parametrize(
    ("built_for", "alpha", "match"),
    [
        (
            0.0,
            0.5,
            GNN_ONLY + r"so alpha must be 0 \(the float 0\.0 or a tensor of 0s\), got alpha = 0\.5" + REMEDY,
        ),
        (0.0, 1.0, GNN_ONLY + r"so alpha must be 0 .*, got alpha = 1;"),
        (0.0, th.full((5, 6, 1), 0.5), GNN_ONLY + r".*got a tensor alpha with values in \[0\.5, 0\.5\]"),
        (0.0, half_but_one(0.0), GNN_ONLY + r".*got a tensor alpha with values in \[0, 0\.5\]"),
        (
            1.0,
            0.0,
            EQ_ONLY + r"so alpha must be 1 \(the float 1\.0 or a tensor of 1s\), got alpha = 0" + REMEDY,
        ),
        (1.0, 0.25, EQ_ONLY + r".*got alpha = 0\.25;"),
        (1.0, th.zeros(5, 6, 1), EQ_ONLY + r".*got a tensor alpha with values in \[0, 0\]"),
        (1.0, half_but_one(1.0), EQ_ONLY + r".*got a tensor alpha with values in \[0\.5, 1\]"),
        ("learned", 1.5, r"alpha must lie in \[0, 1\], got alpha = 1\.5"),
        (0.0, -0.5, r"alpha must lie in \[0, 1\], got alpha = -0\.5"),
    ],
)
def test_a_layer_refuses_an_alpha_its_branches_cannot_honour(built_for, alpha, match: str) -> None:
    layer = PartiallyEquivariantLayer(32, N_VECTORS, symmetry_score=built_for).double()
    h, u, vectors = layer_inputs()
    with pytest.raises(ValueError, match=match):
        layer(h, u, vectors, alpha, None, 5.0)


@pytest.mark.parametrize("built_for", [0.0, 1.0])
def test_a_one_branch_layer_runs_at_its_own_alpha_as_a_float_or_a_tensor(built_for: float) -> None:
    th.manual_seed(0)
    layer = PartiallyEquivariantLayer(32, N_VECTORS, symmetry_score=built_for).double()
    h, u, vectors = layer_inputs()
    h_float, u_float = layer(h, u, vectors, built_for, None, 5.0)
    h_tensor, u_tensor = layer(h, u, vectors, th.full((5, 6, 1), built_for, dtype=th.float64), None, 5.0)
    assert th.equal(h_float, h_tensor) and th.equal(u_float, u_tensor)


@pytest.mark.parametrize(
    ("model", "alpha", "match"),
    [
        ("gnn", 0.5, r"this network has only the non-equivariant \(GNN\) branch .*got alpha = 0\.5" + REMEDY),
        (
            "gnn",
            th.full((5, 6), 0.3),
            r"this network has only the non-equivariant .*values in \[0\.3, 0\.3\]",
        ),
        ("e2gn2", 0.0, r"this network has only the equivariant branch .*so alpha must be 1 .*got alpha = 0;"),
        ("egnn", th.zeros(5, 6), r"this network has only the equivariant branch .*values in \[0, 0\]"),
        ("penguin", th.ones(5), r"alpha has shape \(5,\), expected \(batch=5, nodes=6\)"),
    ],
)
def test_a_network_refuses_an_alpha_its_branches_cannot_honour(model: str, alpha, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        network(model)(*make_graph(), alpha=alpha)


def test_value_network_skips_final_coordinates() -> None:
    net = build_network("e2gn2", N_FEATURES, N_VECTORS, compute_final_coordinates=False).double()
    out = net(*make_graph())
    assert out.u is None and out.h.shape == (5, 6, 32)


def test_phi_h_has_a_skip_connection_on_h() -> None:
    net = network("gnn", n_layers=1)
    layer = net.layers[0]
    with th.no_grad():
        layer.phi_h_node.weight.zero_()
        layer.phi_h_node.bias.zero_()
    positions, vectors, features = make_graph()
    assert th.allclose(net(positions, vectors, features).h, net.embedding(features))


def test_hidden_dim_and_layers_are_configurable() -> None:
    net = build_network("penguin", N_FEATURES, N_VECTORS, hidden_dim=16, n_layers=4).double()
    assert len(net.layers) == 4
    assert net(*make_graph()).h.shape[-1] == 16


# --- bad input --------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("mutate", "match"),
    [
        (lambda p, v, f: (p[0], v, f), r"positions has shape \(6, 2\), expected \(batch, nodes, 2\)"),
        (
            lambda p, v, f: (p, v, f[:, :4]),
            r"features has shape \(5, 4, 4\), expected \(batch=5, nodes=6, 4\)",
        ),
        (lambda p, v, f: (p, v[:, :, :, :1], f), r"vectors has shape \(5, 6, 1, 1\)"),
        (lambda p, v, f: (th.where(p > 0.9, th.nan, p), v, f), "positions .* NaN"),
        (lambda p, v, f: (p, v, f * float("inf")), "features .* NaN or infinite"),
    ],
)
def test_bad_inputs_raise_named_errors(mutate, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        network("penguin")(*mutate(*make_graph()))


def test_bad_mask_shape() -> None:
    with pytest.raises(ValueError, match=r"node_mask has shape \(5, 5\)"):
        network("gnn")(*make_graph(), th.ones(5, 5, dtype=th.float64))


@pytest.mark.parametrize(
    ("score", "match"),
    [
        (lambda x, h: 2 * th.ones(x.shape[:2]), r"outside \[0, 1\]"),
        (lambda x, h: -th.ones(x.shape[:2]), r"outside \[0, 1\]"),
        (lambda x, h: th.ones(x.shape[0]), r"returned shape \(5,\), expected \(5, 6\)"),
    ],
)
def test_bad_symmetry_score_callable(score, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        network("penguin", symmetry_score=score)(*make_graph())


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"symmetry_score": "learn"}, "symmetry_score must be 'learned'"),
        ({"symmetry_score": 1.5}, r"must lie in \[0, 1\]"),
        ({"n_layers": 0}, "n_layers must be >= 1"),
        ({"coordinate_update": "se3"}, "coordinate_update must be one of"),
        (
            {"symmetry_score": th.ones(5, 6)},
            r"got a tensor; pass a tensor alpha to forward\(alpha=\.\.\.\)",
        ),
    ],
)
def test_bad_network_arguments(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        build_network("penguin", N_FEATURES, N_VECTORS, **kwargs)


def test_unknown_model_lists_valid_models() -> None:
    with pytest.raises(
        ValueError, match=r"valid models are \['blend', 'e2gn2', 'egnn', 'gnn', 'penguin', 'rpp'\]"
    ):
        build_network("egnn2", N_FEATURES)


@pytest.mark.parametrize("model", sorted(MODEL_CONFIGS))
@pytest.mark.parametrize("n_layers", [1, 2])
def test_agent_only_output_equals_node_zero_of_the_full_output(model: str, n_layers: int) -> None:
    net = network(model, n_layers=n_layers)
    positions, vectors, features = make_graph()
    node_mask = th.ones(positions.shape[:2], dtype=th.float64)
    node_mask[:, -1] = 0
    full = net(positions, vectors, features, node_mask)
    agent = net(positions, vectors, features, node_mask, agent_only=True)
    assert agent.h.shape == (5, 1, 32) and agent.u.shape == (5, 1, 2)
    assert (agent.h[:, 0] - full.h[:, 0]).abs().max() < 1e-12
    assert (agent.u[:, 0] - full.u[:, 0]).abs().max() < 1e-12
    assert th.equal(agent.alpha, full.alpha)


def reference_layer(layer, h, u, v, alpha):
    """The paper's table evaluated literally, one edge at a time, for node 0 of one graph.

    The message MLPs are EGNN's ``Linear -> SiLU -> Linear -> SiLU`` in the reference form and
    ``Linear -> SiLU -> Linear`` in the affine form; a layer built for alpha = 1 has only the
    equivariant branch.
    """
    n = h.shape[0]
    silu = th.nn.functional.silu

    def edge_mlp(mlp, x):
        if mlp.edge_mlp == "reference":
            return silu(mlp.out(silu(mlp.first.linear(x))))
        return mlp.second(silu(mlp.first.linear(x)))

    m_ij = {}
    m_eq, m_neq, pair = th.zeros(32, dtype=h.dtype), th.zeros(32, dtype=h.dtype), th.zeros(2, dtype=h.dtype)
    for i in range(n):
        for j in range(n):
            if i == j:
                continue
            d2 = ((u[i] - u[j]) ** 2).sum().reshape(1)
            m_ij[i, j] = edge_mlp(layer.phi_m, th.cat([h[i], h[j], d2]))
            if i == 0:
                m_eq = m_eq + m_ij[i, j]
                if layer.has_non_equivariant_branch:
                    z_i, z_j = th.cat([h[i], u[i], v[i].flatten()]), th.cat([h[j], u[j], v[j].flatten()])
                    m_neq = m_neq + edge_mlp(layer.phi_n, th.cat([z_i, z_j]))
                phi_u = layer.phi_u_out(silu(layer.phi_u_in(m_ij[i, j])))
                pair = pair + (u[i] - u[j]) * phi_u
    m_0 = alpha[0] * m_eq + (1 - alpha[0]) * m_neq
    hidden = layer.phi_h_in(th.cat([h[0], m_0]))
    h_new = h[0] + layer.phi_h_node(hidden)
    u_eq = u[0] * layer.phi_e(m_0) + pair + (layer.phi_v(h[0]).unsqueeze(-1) * v[0]).sum(0)
    if not layer.has_non_equivariant_branch:
        return h_new, u_eq
    u_new = alpha[0] * u_eq + (1 - alpha[0]) * layer.phi_h_coord(hidden)
    return h_new, u_new


@pytest.mark.parametrize("edge_mlp", ["reference", "affine"])
@pytest.mark.parametrize("model", ["penguin", "e2gn2"])
def test_layer_matches_the_paper_equations_evaluated_edge_by_edge(model: str, edge_mlp: str) -> None:
    """PEnGUiN (learned alpha) and E2GN2 (alpha = 1) against the paper's table, both edge MLPs."""
    net = network(model, n_layers=1, edge_mlp=edge_mlp)
    layer = net.layers[0]
    assert layer.phi_m.edge_mlp == edge_mlp
    positions, vectors, features = make_graph(batch=2)
    h0 = net.embedding(features)
    alpha = net.node_alpha(positions, features)
    out = net(positions, vectors, features)
    for b in range(2):
        h_ref, u_ref = reference_layer(layer, h0[b], positions[b], vectors[b], alpha[b])
        assert (out.h[b, 0] - h_ref).abs().max() < 1e-12
        assert (out.u[b, 0] - u_ref).abs().max() < 1e-12


def test_the_edge_by_edge_oracle_sees_the_final_silu() -> None:
    """Negative control: evaluating a reference-form layer as if it were affine must disagree."""
    net = network("e2gn2", n_layers=1, edge_mlp="reference")
    layer = net.layers[0]
    positions, vectors, features = make_graph(batch=1)
    out = net(positions, vectors, features)
    layer.phi_m.edge_mlp = "affine"
    layer.phi_m.second = layer.phi_m.out  # the same weights without the final SiLU
    h_ref, u_ref = reference_layer(layer, net.embedding(features)[0], positions[0], vectors[0], th.ones(6))
    assert (out.h[0, 0] - h_ref).abs().max() > 1e-3


@pytest.mark.parametrize(
    ("state_dict_keys", "form"),
    [
        (
            ["policy_net.layers.0.phi_m.out.weight", "policy_net.layers.0.phi_m.first.linear.weight"],
            "reference",
        ),
        (["value_net.layers.1.phi_n.second.bias"], "affine"),
        (["policy_net.embedding.weight"], None),
    ],
)
def test_the_edge_mlp_form_is_read_from_parameter_names(state_dict_keys, form) -> None:
    assert edge_mlp_of_state_dict(dict.fromkeys(state_dict_keys, th.zeros(1))) == form


def test_unknown_edge_mlp_is_named() -> None:
    with pytest.raises(ValueError, match="edge_mlp must be one of \\('reference', 'affine'\\), got 'mlp'"):
        network("penguin", edge_mlp="mlp")
