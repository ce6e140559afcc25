"""The one table of models: a row per model, read by every module that names the models.

A row gives the model's name, its label and colour in reports and figures, its policy, its
graph network (a row of :data:`~sb3_penguin.networks.MODEL_CONFIGS`), its role in the paper's
comparisons and its planning throughput. The networks, the policies, the training script, the
reproduction grid, its claims and its figures read the names from here, so adding a model is
adding a row (with its zoo YAML ``zoo_configs/<name>.yml``, which ``make zoo-configs`` writes,
and, for a graph model, its policy class in :mod:`sb3_penguin.policies`).

This module holds plain data only and imports neither torch nor the experiments:
:mod:`sb3_penguin.networks` and :mod:`sb3_penguin.policies` import it.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

#: ``"graph"``: a graph model of the paper; ``"baseline"``: the paper's non-graph baseline;
#: ``"variant"``: another row's zoo YAML and policy under other policy keyword arguments, a
#: results label of the grid only; ``"ablation"``: an ablation of the learned symmetry score.
Role = Literal["graph", "baseline", "variant", "ablation"]
ROLES: tuple[Role, ...] = ("graph", "baseline", "variant", "ablation")

#: Results label of the hand-designed-alpha PEnGUiN (``symmetry_score = safety_region_score``).
HAND_ALPHA_MODEL = "penguin_hand"


@dataclass(frozen=True)
class Model:
    """One model.

    :param name: the results label; except for a variant, also the zoo YAML
        ``zoo_configs/<name>.yml`` and the ``--policy`` choice of the training script.
    :param label: the display name in reports and figures.
    :param color: the matplotlib colour of its curves.
    :param role: its place in the paper's comparisons (:data:`Role`).
    :param policy: the ``policy`` of its zoo YAML: a dotted class path, or an SB3 policy alias.
    :param network: the :class:`~sb3_penguin.networks.GraphNetwork` arguments that set the model
        apart (its row of :data:`~sb3_penguin.networks.MODEL_CONFIGS`; ``coordinate_update`` only
        where it differs from :data:`~sb3_penguin.layers.DEFAULT_COORDINATE_UPDATE`); None for a
        model without a graph network of its own.
    :param throughput: planning agent-steps per second of one MPE training process with one
        torch thread (PPO with the paper's MPE settings, the reference edge MLP, the network
        kernel), from the one-thread bench run that planned the committed grids, kept as
        ``bench/planning-1thread.json`` (``make bench`` writes new runs to
        ``bench/results-1thread.json``: the planning speeds change with the grids they plan, not
        with every bench run); None for a variant, which is planned as its base.
    :param base: a variant's row, whose zoo YAML it trains with; ``""`` for every other role.
    :param policy_kwargs: a variant's policy keyword arguments over its base's YAML; a
        ``symmetry_score`` that is a dotted path is imported where the run trains.
    :param zoo_title: how the header of its zoo YAML names the model and the algorithm (see
        :mod:`sb3_penguin.experiments.zoo_yaml`); ``""`` for ``"<label> (PPO)"``.
    """

    name: str
    label: str
    color: str
    role: Role
    policy: str
    network: Mapping[str, Any] | None = None
    throughput: float | None = None
    base: str = ""
    policy_kwargs: Mapping[str, Any] = field(default_factory=dict)
    zoo_title: str = ""

    @property
    def zoo(self) -> str:
        """The zoo YAML (and ``--policy`` choice) the model trains with."""
        return self.base or self.name


#: Every model, in the order of the reports' tables and the figures' legends.
ROWS: tuple[Model, ...] = (
    Model(
        name="penguin",
        label="PEnGUiN",
        color="tab:red",
        role="graph",
        policy="sb3_penguin.policies.PenguinPolicy",
        network={"symmetry_score": "learned"},
        throughput=1384.9,
    ),
    Model(
        name="e2gn2",
        label="E2GN2",
        color="tab:blue",
        role="graph",
        policy="sb3_penguin.policies.E2GN2Policy",
        network={"symmetry_score": 1.0},
        throughput=2122.6,
    ),
    Model(
        name="egnn",
        label="EGNN",
        color="tab:green",
        role="graph",
        policy="sb3_penguin.policies.EGNNPolicy",
        network={"symmetry_score": 1.0, "coordinate_update": "egnn"},
        throughput=2259.6,
    ),
    Model(
        name="gnn",
        label="GNN",
        color="tab:orange",
        role="graph",
        policy="sb3_penguin.policies.GNNPolicy",
        network={"symmetry_score": 0.0},
        throughput=2837.9,
    ),
    # Planned as fast as the GNN (it measured faster), which keeps the estimate on the safe side.
    Model(
        name="mlp",
        label="MLP",
        color="tab:gray",
        role="baseline",
        policy="MultiInputPolicy",
        throughput=2837.9,
        zoo_title="SB3 MultiInputPolicy (MLP on the graph Dict, an extra baseline) (PPO)",
    ),
    Model(
        name=HAND_ALPHA_MODEL,
        label="PEnGUiN, hand alpha",
        color="tab:purple",
        role="variant",
        policy="sb3_penguin.policies.PenguinPolicy",
        base="penguin",
        policy_kwargs={"symmetry_score": "penguin_envs.mpe.asymmetries.safety_region_score"},
    ),
    # Both branches at a fixed alpha = 0.5 and no Equivariance Estimator. RPP's prior (stronger
    # weight decay on the non-equivariant branch) is in RPPPolicy's optimizer, not the network.
    Model(
        name="blend",
        label="Blend (alpha = 0.5)",
        color="tab:brown",
        role="ablation",
        policy="sb3_penguin.policies.BlendPolicy",
        network={"symmetry_score": 0.5},
        throughput=1464.8,
        zoo_title="Blend (alpha = 0.5 ablation; PPO)",
    ),
    Model(
        name="rpp",
        label="RPP",
        color="tab:olive",
        role="ablation",
        policy="sb3_penguin.policies.RPPPolicy",
        network={"symmetry_score": 0.5},
        throughput=1483.1,
        zoo_title="RPP (Residual Pathway Priors ablation; PPO)",
    ),
)
#: The rows by name.
MODELS: dict[str, Model] = {row.name: row for row in ROWS}


def names(*roles: Role) -> tuple[str, ...]:
    """The names of the rows of the given roles, in the table's order.

    :param roles: roles of :data:`Role`.
    """
    unknown = set(roles) - set(ROLES)
    if unknown:
        raise ValueError(f"unknown roles {sorted(unknown)}; valid roles are {list(ROLES)}")
    return tuple(row.name for row in ROWS if row.role in roles)


#: The four graph models of the paper.
GRAPH_MODELS: tuple[str, ...] = names("graph")
#: The ablations of the learned symmetry score, trained like the graph models.
ABLATION_MODELS: tuple[str, ...] = names("ablation")
#: The models with a zoo YAML of their own: every row but the variants.
ZOO_MODELS: tuple[str, ...] = names("graph", "baseline", "ablation")
#: The models with a graph network of their own.
NETWORK_MODELS: tuple[str, ...] = tuple(row.name for row in ROWS if row.network is not None)
