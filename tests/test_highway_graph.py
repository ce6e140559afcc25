"""Vehicle graphs: the shared format, the scales, what each channel holds, and how a rotation or
reflection of the vehicles acts on them (as ``penguin_envs.graph.transform`` says)."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from conftest import highway_team

from penguin_envs import HIGHWAY_IDS
from penguin_envs.graph import check_graph_space, transform
from penguin_envs.highway.envs import MultiAgentRacetrackEnv, MultiAgentRoundaboutEnv
from penguin_envs.highway.observation import FEATURE_NAMES, lane_features, road_centre, vehicle_graphs
from sb3_penguin.equivariance import random_o2

CLASSES = {"Racetrack-v0": MultiAgentRacetrackEnv, "Roundabout-v0": MultiAgentRoundaboutEnv}
OBS_TOL = 1e-5


def team(env_id: str, seed: int = 0, **kwargs):
    return highway_team(CLASSES[env_id], seed, **kwargs)


def g_matrix(seed: int, reflection: bool) -> np.ndarray:
    return random_o2(th.Generator().manual_seed(seed), reflection=reflection).numpy()


def rotate_headings(headings: np.ndarray, g: np.ndarray) -> np.ndarray:
    direction = np.stack([np.cos(headings), np.sin(headings)], axis=-1) @ g.T
    return np.arctan2(direction[..., 1], direction[..., 0])


def random_scene(rng: np.random.Generator, m: int) -> dict:
    return {
        "positions": rng.uniform(-80, 80, (m, 2)),
        "headings": rng.uniform(-np.pi, np.pi, m),
        "speeds": rng.uniform(0, 20, m),
        "road_features": np.column_stack(
            [rng.integers(0, 2, m), rng.uniform(-0.5, 0.5, m), rng.uniform(-1, 1, (m, 2))]
        ),
        "observers": np.array([2, 0, 4]),
        "controlled": np.isin(np.arange(m), [0, 2, 4]),
    }


GRAPH_KWARGS = {
    "n_nodes": 4,
    "perception_distance": 45.0,
    "origin": np.array([10.0, -5.0]),
    "length_scale": 50.0,
    "velocity_scale": 20.0,
}


# -- symmetry ----------------------------------------------------------------------------------
@pytest.mark.parametrize("reflection", [False, True])
@pytest.mark.parametrize("seed", range(4))
def test_rotating_the_vehicles_transforms_the_graph_as_transform_says(seed, reflection):
    rng = np.random.default_rng(seed)
    scene = random_scene(rng, m=12)
    g = g_matrix(seed, reflection)
    origin = GRAPH_KWARGS["origin"]
    rotated = dict(scene)
    rotated["positions"] = origin + (scene["positions"] - origin) @ g.T  # about the road centre
    rotated["headings"] = rotate_headings(scene["headings"], g)  # velocities turn with the headings
    expected = transform(vehicle_graphs(**scene, **GRAPH_KWARGS), g)
    actual = vehicle_graphs(**rotated, **GRAPH_KWARGS)
    for key in ("positions", "vectors"):
        np.testing.assert_allclose(actual[key], expected[key], atol=OBS_TOL)
    np.testing.assert_array_equal(actual["mask"], expected["mask"])
    np.testing.assert_allclose(actual["features"], expected["features"], atol=1e-6)
    assert 0 < actual["mask"].sum() < actual["mask"].size  # some out of range: the selection is tested too


@pytest.mark.parametrize("env_id", HIGHWAY_IDS)
@pytest.mark.parametrize("reflection", [False, True])
def test_rotating_a_scene_about_the_road_centre_in_the_env(env_id, reflection):
    """In the env the road does not turn with the vehicles: the equivariant channels transform,
    node types and speeds stay, and the road-frame invariants change (the symmetry breaking)."""
    env = team(env_id, seed=1, controlled_vehicles=3)
    env.step(np.zeros((3, 1), np.float32) if env_id == "Racetrack-v0" else np.ones(3, np.int64))
    before = env.observation_type.observe()
    g = g_matrix(7, reflection)
    for vehicle in env.road.vehicles:
        vehicle.position = env.road_origin + (vehicle.position - env.road_origin) @ g.T
        vehicle.heading = float(rotate_headings(np.array(vehicle.heading), g))
        vehicle.on_state_update()
    after = env.observation_type.observe()
    expected = transform(before, g)
    for key in ("positions", "vectors"):
        np.testing.assert_allclose(after[key], expected[key], atol=OBS_TOL)
    np.testing.assert_array_equal(after["mask"], before["mask"])
    for name in ("self", "teammate", "traffic", "speed"):
        column = FEATURE_NAMES.index(name)
        np.testing.assert_allclose(after["features"][..., column], before["features"][..., column], atol=1e-6)
    road = slice(FEATURE_NAMES.index("on_road"), FEATURE_NAMES.index("speed"))
    assert not np.allclose(after["features"][..., road], before["features"][..., road], atol=1e-3)


# -- format and channels -----------------------------------------------------------------------
@pytest.mark.parametrize("env_id", HIGHWAY_IDS)
@pytest.mark.parametrize("n", [1, 2, 3])
def test_graphs_follow_the_shared_format(env_id, n):
    env = team(env_id, seed=n, controlled_vehicles=n)
    n_nodes, n_features, n_vectors = check_graph_space(env.agent_observation_space)
    assert (n_features, n_vectors) == (8, 2) and n_nodes == env.config["observed_vehicles"] + 1
    obs = env.observation_type.observe()
    assert all(value.dtype == np.float32 for value in obs.values())
    vehicles = env.road.vehicles
    length, speed_scale = env.config["length_scale"], env.config["velocity_scale"]
    for agent, observer in enumerate(env.controlled_vehicles):
        graph = {key: value[agent] for key, value in obs.items()}
        others = sorted(
            (v for v in vehicles if v is not observer),
            key=lambda v: np.linalg.norm(v.position - observer.position),
        )
        seen = [observer] + others[: n_nodes - 1]
        assert graph["mask"].tolist() == [1.0] * len(seen) + [0.0] * (n_nodes - len(seen))
        for k, vehicle in enumerate(seen):
            direction = np.array([np.cos(vehicle.heading), np.sin(vehicle.heading)])
            np.testing.assert_allclose(
                graph["positions"][k], (vehicle.position - env.road_origin) / length, atol=1e-6
            )
            np.testing.assert_allclose(graph["vectors"][k, 0], vehicle.velocity / speed_scale, atol=1e-6)
            np.testing.assert_allclose(graph["vectors"][k, 1], direction, atol=1e-6)
            is_controlled = any(vehicle is v for v in env.controlled_vehicles)
            types = [k == 0, is_controlled and k > 0, not is_controlled]
            np.testing.assert_array_equal(graph["features"][k, :3], np.array(types, np.float32))
            np.testing.assert_allclose(graph["features"][k, 3:7], lane_features(vehicle), atol=1e-6)
            assert graph["features"][k, 7] == pytest.approx(vehicle.speed / speed_scale, abs=1e-6)
        for key in ("positions", "vectors", "features"):
            assert not np.any(graph[key][len(seen) :])  # padding is all zeros


@pytest.mark.parametrize(
    ("kwargs", "max_nodes"),
    [({"observed_vehicles": 1}, 2), ({"observed_vehicles": 0}, 1), ({"perception_distance": 1e-3}, 1)],
)
def test_observed_count_and_perception_distance(kwargs, max_nodes):
    env = team("Roundabout-v0", **kwargs)
    obs = env.observation_type.observe()
    assert obs["mask"].shape[1] == kwargs.get("observed_vehicles", 7) + 1
    np.testing.assert_array_equal(obs["mask"].sum(axis=1), max_nodes)


def test_nearest_vehicles_are_kept_and_the_far_ones_dropped():
    positions = np.array([[0.0, 0.0], [30.0, 0.0], [0.0, -10.0], [5.0, 5.0], [100.0, 0.0]])
    out = vehicle_graphs(
        positions,
        np.zeros(5),
        np.ones(5),
        np.zeros((5, 4)),
        np.array([0]),
        np.array([True, False, False, False, False]),
        n_nodes=3,
        perception_distance=50.0,
        origin=np.zeros(2),
        length_scale=10.0,
        velocity_scale=1.0,
    )
    np.testing.assert_allclose(out["positions"][0], positions[[0, 3, 2]] / 10.0)  # the nearest two
    out = vehicle_graphs(
        positions,
        np.zeros(5),
        np.ones(5),
        np.zeros((5, 4)),
        np.array([0]),
        np.zeros(5, bool),
        n_nodes=6,
        perception_distance=50.0,
        origin=np.zeros(2),
        length_scale=10.0,
        velocity_scale=1.0,
    )
    assert out["mask"][0].tolist() == [1, 1, 1, 1, 0, 0]  # the vehicle 100 m away is not seen


@pytest.mark.parametrize(
    ("env_id", "centre"), [("Racetrack-v0", (56.55, -19.05)), ("Roundabout-v0", (0.0, 0.0))]
)
def test_positions_are_centred_on_the_road_by_default(env_id, centre):
    env = team(env_id)
    np.testing.assert_allclose(env.road_origin, centre, atol=0.01)
    np.testing.assert_allclose(road_centre(env.road.network), env.road_origin)
    moved = team(env_id, origin=(1.0, 2.0), length_scale=10.0)
    obs = moved.observation_type.observe()
    expected = (moved.controlled_vehicles[0].position - np.array([1.0, 2.0])) / 10.0
    np.testing.assert_allclose(obs["positions"][0, 0], expected, atol=1e-5)


@pytest.mark.parametrize(
    ("lateral", "angle"), [(0.0, 0.0), (1.25, 0.0), (-2.0, 0.3), (0.5, -2.5), (4.0, 1.0)]
)
def test_lane_features_are_the_road_frame_offsets(lateral, angle):
    env = team("Racetrack-v0")
    vehicle = env.controlled_vehicles[0]
    lane = env.road.network.get_lane(("a", "b", 0))
    vehicle.position = lane.position(20.0, lateral)
    vehicle.heading = lane.heading_at(20.0) + angle
    vehicle.on_state_update()
    if abs(lateral) <= 2.5:
        assert vehicle.lane is lane
        on_road, offset, sin_angle, cos_angle = lane_features(vehicle)
        assert on_road == 1.0 and offset == pytest.approx(lateral / 5.0)
        assert (sin_angle, cos_angle) == pytest.approx((np.sin(angle), np.cos(angle)))
    else:  # nearer to the neighbouring lane: the offset is measured from that lane's centre
        assert vehicle.lane_index == ("a", "b", 1)
        assert lane_features(vehicle)[1] == pytest.approx((lateral - 5.0) / 5.0)
