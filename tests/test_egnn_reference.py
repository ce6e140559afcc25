"""The ``egnn`` model against an independent transcription of the EGNN authors' reference layer.

The reference is ``E_GCL`` of vgsatorras/egnn (``models/egnn_clean/egnn_clean.py``) with the
velocity term of ``E_GCL_vel`` (``models/gcl.py``), rewritten here in its own terms: an edge list
``(row, col)`` with ``row`` the receiver, ``coords_agg="mean"``, a residual node MLP, no attention,
no normalisation, no tanh. The weights of our layers are copied into it one to one, and the
outputs must agree to 1e-9 in float64, for 1 to 3 layers, with and without velocity, on complete
and on padded graphs.
"""

from __future__ import annotations

import pytest
import torch as th
from conftest import TOL
from torch import nn

from sb3_penguin.networks import build_network


class ReferenceEGCL(nn.Module):
    """``E_GCL`` (plus ``E_GCL_vel``'s ``coord_mlp_vel``) as the EGNN authors wrote it."""

    def __init__(self, hidden_nf: int, velocity: bool) -> None:
        super().__init__()
        act_fn = nn.SiLU()
        self.edge_mlp = nn.Sequential(
            nn.Linear(2 * hidden_nf + 1, hidden_nf), act_fn, nn.Linear(hidden_nf, hidden_nf), act_fn
        )
        self.node_mlp = nn.Sequential(
            nn.Linear(2 * hidden_nf, hidden_nf), act_fn, nn.Linear(hidden_nf, hidden_nf)
        )
        self.coord_mlp = nn.Sequential(
            nn.Linear(hidden_nf, hidden_nf), act_fn, nn.Linear(hidden_nf, 1, bias=False)
        )
        self.coord_mlp_vel = (
            nn.Sequential(nn.Linear(hidden_nf, hidden_nf), act_fn, nn.Linear(hidden_nf, 1))
            if velocity
            else None
        )

    @staticmethod
    def segment_sum(data: th.Tensor, segment_ids: th.Tensor, num_segments: int) -> th.Tensor:
        result = data.new_zeros((num_segments, data.size(1)))
        return result.index_add_(0, segment_ids, data)

    def segment_mean(self, data: th.Tensor, segment_ids: th.Tensor, num_segments: int) -> th.Tensor:
        count = self.segment_sum(th.ones_like(data), segment_ids, num_segments)
        return self.segment_sum(data, segment_ids, num_segments) / count.clamp(min=1)

    def forward(
        self, h: th.Tensor, edge_index: tuple[th.Tensor, th.Tensor], coord: th.Tensor, vel: th.Tensor | None
    ) -> tuple[th.Tensor, th.Tensor]:
        row, col = edge_index
        coord_diff = coord[row] - coord[col]
        radial = (coord_diff**2).sum(1, keepdim=True)
        edge_feat = self.edge_mlp(th.cat([h[row], h[col], radial], dim=1))
        trans = coord_diff * self.coord_mlp(edge_feat)
        new_coord = coord + self.segment_mean(trans, row, coord.size(0))
        if self.coord_mlp_vel is not None:
            new_coord = new_coord + self.coord_mlp_vel(h) * vel
        agg = self.segment_sum(edge_feat, row, h.size(0))
        new_h = h + self.node_mlp(th.cat([h, agg], dim=1))
        return new_h, new_coord


def copy_weights(layer, reference: ReferenceEGCL) -> None:
    """Map one of our ``egnn`` layers onto the reference layer, weight for weight."""
    pairs = [
        (reference.edge_mlp[0], layer.phi_m.first.linear),
        (reference.edge_mlp[2], layer.phi_m.out),
        (reference.coord_mlp[0], layer.phi_u_in),
        (reference.coord_mlp[2], layer.phi_u_out),
        (reference.node_mlp[0], layer.phi_h_in[0]),
        (reference.node_mlp[2], layer.phi_h_node),
    ]
    if reference.coord_mlp_vel is not None:
        pairs += [(reference.coord_mlp_vel[0], layer.phi_v[0]), (reference.coord_mlp_vel[2], layer.phi_v[2])]
    with th.no_grad():
        for theirs, ours in pairs:
            theirs.weight.copy_(ours.weight)
            if theirs.bias is not None:
                theirs.bias.copy_(ours.bias)


def egnn_network(n_layers: int, velocity: bool, seed: int = 0):
    th.manual_seed(seed)
    net = build_network("egnn", n_features=3, n_vectors=1 if velocity else 0, n_layers=n_layers).double()
    for name, param in net.named_parameters():
        if "phi_u_out" in name:  # break EGNN's tiny init so that coordinate errors show
            th.nn.init.normal_(param, std=0.3)
    return net


def reference_outputs(net, positions, vectors, features, n_real: int, velocity: bool):
    """The reference stack on graph 0's first ``n_real`` nodes, from our embedding of them."""
    references = []
    for layer in net.layers:
        reference = ReferenceEGCL(net.hidden_dim, velocity).double()
        copy_weights(layer, reference)
        references.append(reference)
    nodes = th.arange(n_real)
    row, col = th.meshgrid(nodes, nodes, indexing="ij")
    keep = row != col
    edge_index = (row[keep], col[keep])
    h = net.embedding(features[0, :n_real])
    coord = positions[0, :n_real]
    vel = vectors[0, :n_real, 0] if velocity else None
    for reference in references:
        h, coord = reference(h, edge_index, coord, vel)
    return h, coord


@pytest.mark.parametrize("n_layers", [1, 2, 3])
@pytest.mark.parametrize("velocity", [True, False])
@pytest.mark.parametrize("n_padding", [0, 2])
def test_egnn_is_the_reference_e_gcl(n_layers: int, velocity: bool, n_padding: int) -> None:
    net = egnn_network(n_layers, velocity)
    n_real, n_nodes = 5, 5 + n_padding
    generator = th.Generator().manual_seed(1)
    positions = 2 * th.rand(1, n_nodes, 2, generator=generator, dtype=th.float64) - 1
    vectors = th.randn(1, n_nodes, 1 if velocity else 0, 2, generator=generator, dtype=th.float64)
    features = th.randn(1, n_nodes, 3, generator=generator, dtype=th.float64)
    mask = th.zeros(1, n_nodes, dtype=th.float64)
    mask[0, :n_real] = 1.0
    out = net(positions, vectors, features, mask if n_padding else None)
    h_ref, u_ref = reference_outputs(net, positions, vectors, features, n_real, velocity)
    assert (out.h[0, :n_real] - h_ref).abs().max() < TOL
    assert (out.u[0, :n_real] - u_ref).abs().max() < TOL


def test_the_transcription_catches_a_sum_in_place_of_the_mean() -> None:
    """Negative control: EGNN's mean over neighbours replaced by a sum must be caught."""
    net = egnn_network(2, velocity=True)
    generator = th.Generator().manual_seed(1)
    positions = 2 * th.rand(1, 5, 2, generator=generator, dtype=th.float64) - 1
    vectors = th.randn(1, 5, 1, 2, generator=generator, dtype=th.float64)
    features = th.randn(1, 5, 3, generator=generator, dtype=th.float64)
    h_ref, u_ref = reference_outputs(net, positions, vectors, features, 5, velocity=True)
    for reference_layer in net.layers:
        reference_layer.coordinate_update = "e2gn2"  # no mean: u_i phi_e(m_i) + sum_j ...
        reference_layer.phi_e = lambda message: th.ones_like(message[..., :1])
    out = net(positions, vectors, features)
    assert (out.u[0] - u_ref).abs().max() > 1e-3
