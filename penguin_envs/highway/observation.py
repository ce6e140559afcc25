"""Vehicle graphs: the highway-env scene as seen by each controlled vehicle, in the shared format.

Each controlled vehicle ``i`` observes one graph (see :mod:`penguin_envs.graph`): node 0 is
vehicle ``i`` itself, then up to ``observed_vehicles`` other vehicles (controlled teammates and
traffic alike) within ``perception_distance`` metres, nearest first, then padding (``mask = 0``
and all zeros). The channels are:

===================== =========================================================================
``positions (N, 2)``  ``(p - origin) / length_scale``: world positions, centred on the road's
                      centre and scaled by **one isotropic length**, so that a rotation or a
                      reflection of the world about the road centre acts on them as ``x -> g x``
``vectors (N, 2, 2)`` channel 0: velocity ``speed * (cos h, sin h) / velocity_scale`` (one
                      isotropic velocity scale; highway-env's own ``velocity``, no slip angle);
                      channel 1: the heading unit vector ``(cos h, sin h)``
``features (N, 8)``   invariant: :data:`FEATURE_NAMES`
``mask (N,)``         1 for a real node, 0 for padding
===================== =========================================================================

Why these invariant features. The road is what breaks the O(2) symmetry here (the paper's
"regional equivariance"): the same relative configuration of vehicles calls for a different
steering command at a different place on the track. The positions carry where a vehicle is, so
a partially equivariant model *can* learn the road from them; the road-frame invariants give
it the local road geometry directly, and they are exactly what highway-env's rewards read:

- ``self``, ``teammate``, ``traffic``: one-hot node type (the observer, another controlled
  vehicle, an uncontrolled IDM vehicle), the analogue of MPE's entity-type features;
- ``on_road``: 1 while the vehicle is on its lane (highway-env's ``vehicle.on_road``; every
  reward is multiplied by it and racetrack terminates without it);
- ``lateral_offset``: signed lateral offset from the centre of the vehicle's current lane
  divided by that lane's width (``+-0.5`` at the lane's edges; racetrack's lane-centring reward
  is a function of it);
- ``sin_heading_offset``, ``cos_heading_offset``: the angle between the vehicle's heading and
  the lane's heading at its position (what a lane-keeping steering command must cancel; sin and
  cos so that it is continuous);
- ``speed``: ``speed / velocity_scale`` (the norm of the velocity channel, given to the
  invariant branch directly; roundabout's high-speed reward is a function of it).

Under the world's O(2) action these features are constant *by definition*: they are measured
in the road's frame, and :func:`~penguin_envs.graph.transform` leaves them alone. That is the
point: an equivariant model sees the road only through them, and cannot tell apart two places
where they coincide.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from gymnasium import spaces
from highway_env.envs.common.observation import ObservationType

from penguin_envs.graph import FEATURES, MASK, POSITIONS, VECTORS, graph_space, stack_space

if TYPE_CHECKING:
    from highway_env.envs.common.abstract import AbstractEnv
    from highway_env.road.road import RoadNetwork
    from highway_env.vehicle.kinematics import Vehicle

#: Invariant node features, in column order.
FEATURE_NAMES = (
    "self",
    "teammate",
    "traffic",
    "on_road",
    "lateral_offset",
    "sin_heading_offset",
    "cos_heading_offset",
    "speed",
)
#: Road-frame columns of :data:`FEATURE_NAMES` that :func:`lane_features` computes per vehicle.
LANE_FEATURE_NAMES = FEATURE_NAMES[3:7]
N_FEATURES = len(FEATURE_NAMES)
#: Vector channels: velocity, heading unit vector.
N_VECTORS = 2


def road_centre(network: RoadNetwork, samples: int = 50) -> np.ndarray:
    """The centre of the bounding box of every lane (edges included) of a road network, in metres.

    :param network: highway-env road network.
    :param samples: points per lane along its length.
    """
    points = []
    for lane in network.lanes_list():
        for s in np.linspace(0.0, lane.length, samples):
            half = lane.width_at(s) / 2
            points.append(lane.position(s, -half))
            points.append(lane.position(s, half))
    points_array = np.asarray(points, dtype=np.float64)
    return (points_array.min(axis=0) + points_array.max(axis=0)) / 2


def lane_features(vehicle: Vehicle) -> np.ndarray:
    """The road-frame invariants of one vehicle, :data:`LANE_FEATURE_NAMES` in order.

    Uses the vehicle's current (closest) lane, as highway-env's own rewards do.
    """
    lane = vehicle.lane
    if lane is None:  # a vehicle placed without a road: no road frame, report off-road
        return np.array([0.0, 0.0, 0.0, 1.0])
    longitudinal, lateral = lane.local_coordinates(vehicle.position)
    angle = lane.local_angle(vehicle.heading, longitudinal)
    width = lane.width_at(longitudinal)
    on_road = lane.on_lane(vehicle.position, longitudinal, lateral)
    return np.array([float(on_road), lateral / width, np.sin(angle), np.cos(angle)])


def vehicle_graphs(
    positions: np.ndarray,
    headings: np.ndarray,
    speeds: np.ndarray,
    road_features: np.ndarray,
    observers: np.ndarray,
    controlled: np.ndarray,
    *,
    n_nodes: int,
    perception_distance: float,
    origin: np.ndarray,
    length_scale: float,
    velocity_scale: float,
) -> dict[str, np.ndarray]:
    """The stacked graphs of ``A`` observing vehicles (a pure function of the vehicles' state).

    :param positions: ``(M, 2)`` world positions of all ``M`` vehicles [m].
    :param headings: ``(M,)`` headings [rad].
    :param speeds: ``(M,)`` speeds [m/s].
    :param road_features: ``(M, 4)`` road-frame invariants (:data:`LANE_FEATURE_NAMES`).
    :param observers: ``(A,)`` indices of the observing vehicles (the controlled ones, in agent order).
    :param controlled: ``(M,)`` bool, whether each vehicle is controlled by an agent.
    :param n_nodes: nodes per graph ``N`` (the observer and up to ``N - 1`` others).
    :param perception_distance: others farther than this [m] are not observed.
    :param origin: ``(2,)`` world point mapped to 0 [m].
    :param length_scale: positions are divided by it [m].
    :param velocity_scale: velocities and speeds are divided by it [m/s].
    :return: ``positions (A, N, 2)``, ``vectors (A, N, 2, 2)``, ``features (A, N, 8)``,
        ``mask (A, N)``, all float32.
    """
    positions = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
    headings = np.asarray(headings, dtype=np.float64)
    speeds = np.asarray(speeds, dtype=np.float64)
    observers = np.asarray(observers, dtype=np.int64)
    controlled = np.asarray(controlled, dtype=bool)
    n_vehicles, n_agents = len(positions), len(observers)

    direction = np.stack([np.cos(headings), np.sin(headings)], axis=-1)
    node_positions = (positions - origin) / length_scale
    node_vectors = np.stack([speeds[:, None] * direction / velocity_scale, direction], axis=1)
    node_features = np.zeros((n_vehicles, N_FEATURES))
    node_features[:, 1] = controlled  # 'teammate' for every controlled vehicle but the observer
    node_features[:, 2] = ~controlled
    node_features[:, 3:7] = road_features
    node_features[:, 7] = speeds / velocity_scale

    # Who each observer sees: itself first (distance -1), then the nearest others in range;
    # distances are O(2)-invariant, so the selection and its order commute with the symmetry.
    # Rounded to 1 um so that exact ties (roundabout entries are placed 4-fold symmetrically)
    # stay ties, in index order, when round-off of a rotated scene would split them.
    distances = np.linalg.norm(positions[None, :, :] - positions[observers][:, None, :], axis=-1)
    distances = np.round(distances, 6)
    distances[np.arange(n_agents), observers] = -1.0
    distances[distances >= perception_distance] = np.inf
    order = np.argsort(distances, axis=1, kind="stable")[:, :n_nodes]
    seen = np.take_along_axis(distances, order, axis=1) < np.inf

    out = {
        POSITIONS: np.zeros((n_agents, n_nodes, 2), np.float32),
        VECTORS: np.zeros((n_agents, n_nodes, N_VECTORS, 2), np.float32),
        FEATURES: np.zeros((n_agents, n_nodes, N_FEATURES), np.float32),
        MASK: np.zeros((n_agents, n_nodes), np.float32),
    }
    width = order.shape[1]
    out[POSITIONS][:, :width] = node_positions[order] * seen[..., None]
    out[VECTORS][:, :width] = node_vectors[order] * seen[..., None, None]
    out[FEATURES][:, :width] = node_features[order] * seen[..., None]
    out[FEATURES][:, 0, 0] = 1.0  # self
    out[FEATURES][:, 0, 1] = 0.0  # ... is not its own teammate
    out[MASK][:, :width] = seen
    return out


class VehicleGraphObservation(ObservationType):
    """highway-env observation type that returns every controlled vehicle's graph, stacked.

    It reads its settings from the env's config (``observed_vehicles``, ``perception_distance``,
    ``length_scale``, ``velocity_scale``) and the env's ``road_origin``.

    :param env: a multi-agent env of :mod:`penguin_envs.highway.envs`.
    """

    def __init__(self, env: AbstractEnv, **kwargs: object) -> None:
        super().__init__(env)
        config = env.config
        self.n_agents = int(config["controlled_vehicles"])
        self.n_nodes = int(config["observed_vehicles"]) + 1
        self.perception_distance = float(config["perception_distance"])
        self.length_scale = float(config["length_scale"])
        self.velocity_scale = float(config["velocity_scale"])

    def agent_space(self) -> spaces.Dict:
        """One agent's graph space."""
        return graph_space(self.n_nodes, N_FEATURES, N_VECTORS)

    def space(self) -> spaces.Dict:
        """The stacked graphs of all agents: a leading agent axis on every key."""
        return stack_space(self.agent_space(), self.n_agents)

    def observe(self) -> dict[str, np.ndarray]:
        """Every controlled vehicle's graph of the current scene."""
        vehicles = self.env.road.vehicles
        index = {id(vehicle): k for k, vehicle in enumerate(vehicles)}
        observers = np.array([index[id(vehicle)] for vehicle in self.env.controlled_vehicles], np.int64)
        controlled = np.zeros(len(vehicles), dtype=bool)
        controlled[observers] = True
        return vehicle_graphs(
            np.array([vehicle.position for vehicle in vehicles]),
            np.array([vehicle.heading for vehicle in vehicles]),
            np.array([vehicle.speed for vehicle in vehicles]),
            np.array([lane_features(vehicle) for vehicle in vehicles]),
            observers,
            controlled,
            n_nodes=self.n_nodes,
            perception_distance=self.perception_distance,
            origin=self.env.road_origin,
            length_scale=self.length_scale,
            velocity_scale=self.velocity_scale,
        )
