"""One semantic test per asymmetry, the scripted evader, the action mapping and mpe2 fidelity."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import TOL

import penguin_envs
from penguin_envs.mpe.asymmetries import PenaltyRegion
from penguin_envs.mpe.compat import simple_spread_env, simple_tag_env
from penguin_envs.mpe.core import forces_to_mpe_actions
from penguin_envs.mpe.evader import EvaderPolicy, evader_force


def core_of(env_id: str, **kwargs):
    return penguin_envs.parallel_env(env_id, **kwargs).core


def place(core, positions: dict[str, tuple[float, float]], velocity: float | None = 0.0) -> None:
    """Set the named entities' positions (and, unless None, every velocity)."""
    state = core.get_state()
    names = core.entity_names
    for name, position in positions.items():
        state["p_pos"][names.index(name)] = position
    if velocity is not None:
        state["p_vel"][:] = velocity
    core.set_state(state)


# -- Bias --------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("plain", "biased", "bias"),
    [
        ("Spread-v0", "SpreadBias-v0", (0.3, 0.0)),
        ("Tag-v0", "TagBias-v0", (0.3, 0.0)),
        ("SpreadDecoy-v0", "SpreadDecoy-v0", (0.6, -0.2)),  # composed with kwargs
        ("TagDecoy-v0", "TagDecoy-v0", (-0.1, 0.4)),
    ],
)
def test_bias_is_on_observations_of_non_team_entities_only(plain, biased, bias):
    a = core_of(plain)
    b = core_of(biased, obs_bias=bias) if plain == biased else core_of(biased)
    obs_a, obs_b = a.reset(seed=5), b.reset(seed=5)
    rng = np.random.default_rng(0)
    for _ in range(10):
        forces = rng.normal(size=(3, 2))
        obs_a, rew_a, _, _ = a.step(forces)
        obs_b, rew_b, _, _ = b.step(forces)
        np.testing.assert_array_equal(rew_a, rew_b)  # rewards use the true positions
        for key in ("p_pos", "p_vel"):
            np.testing.assert_array_equal(a.get_state()[key], b.get_state()[key])
    np.testing.assert_array_equal(obs_a["positions"][:, :3], obs_b["positions"][:, :3])  # team unshifted
    shift = obs_b["positions"][:, 3:] - obs_a["positions"][:, 3:]
    np.testing.assert_allclose(shift, np.broadcast_to(bias, shift.shape), atol=1e-6)
    for key in ("vectors", "features", "mask"):
        np.testing.assert_array_equal(obs_a[key], obs_b[key])  # velocities unchanged


# -- Safety ------------------------------------------------------------------------------------
REGION_POINTS = [
    ((1e-6, 1e-6), True),
    ((0.5, 0.5), True),
    ((3.0, 2.0), True),
    ((0.0, 0.5), False),  # on the boundary: x > 0 is strict
    ((0.5, 0.0), False),
    ((-1e-6, 0.5), False),
    ((0.5, -1e-6), False),
    ((-0.5, -0.5), False),
]


@pytest.mark.parametrize(
    ("plain", "safety", "penalty"),
    [("Spread-v0", "SpreadSafety-v0", -5.0), ("Tag-v0", "TagSafety-v0", -15.0)],
)
@pytest.mark.parametrize(("point", "inside"), REGION_POINTS, ids=[str(p) for p, _ in REGION_POINTS])
def test_penalty_is_exact_and_exactly_on_the_region(plain, safety, penalty, point, inside):
    a, b = core_of(plain), core_of(safety)
    for core in (a, b):
        core.reset(seed=0)
        agents = core.agents
        layout = {agents[0]: point, agents[1]: (-0.8, -0.8), agents[2]: (-0.8, 0.9)}
        if plain == "Tag-v0":
            layout["agent_0"] = (-0.9, -0.1)
            layout.update({"landmark 0": (-5.0, 5.0), "landmark 1": (5.0, -5.0)})
        place(core, layout)
    _, rew_a, _, _ = a.step(np.zeros((3, 2)))
    _, rew_b, _, _ = b.step(np.zeros((3, 2)))
    # exactly the penalty (spread's local_ratio = 0.5 does not halve it), only for agent 0
    expected = [penalty if inside else 0.0, 0.0, 0.0]
    assert (rew_b - rew_a).tolist() == pytest.approx(expected, abs=1e-12)


def test_penalty_region_and_magnitude_are_knobs():
    a = core_of("Spread-v0")
    b = core_of("Spread-v0", safety_penalty=-2.5, safety_region=(-1.0, -1.0, 0.0, 0.0))
    for core in (a, b):
        core.reset(seed=0)
        place(core, {"agent_0": (-0.5, -0.5), "agent_1": (0.5, 0.5), "agent_2": (0.5, -0.5)})
    _, rew_a, _, _ = a.step(np.zeros((3, 2)))
    _, rew_b, _, _ = b.step(np.zeros((3, 2)))
    assert (rew_b - rew_a).tolist() == pytest.approx([-2.5, 0.0, 0.0], abs=1e-12)


@pytest.mark.parametrize(("env_id", "ever_inside"), [("SpreadSafety-v0", False), ("Spread-v0", True)])
def test_spread_safety_agents_never_spawn_in_the_region(env_id, ever_inside):
    core = core_of(env_id)
    quadrant = PenaltyRegion(-5.0)  # the paper's x > 0, y > 0
    inside = 0
    for seed in range(200):
        core.reset(seed=seed)
        inside += int(quadrant.contains(np.array([agent.state.p_pos for agent in core.learners])).sum())
    assert (inside > 0) == ever_inside  # the plain variant does spawn there, so the test can fail


# -- Decoy -------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("env_id", "real_names", "real_positions", "n_decoys"),
    [
        (
            "SpreadDecoy-v0",
            ["landmark 0", "landmark 1", "landmark 2"],
            [(1.5, 0.9), (-0.9, 0.0), (-0.5, -0.5)],
            3,
        ),
        ("TagDecoy-v0", ["agent_0"], [(0.75, 0.75)], 1),
    ],
)
@pytest.mark.parametrize("seed", [0, 1])
def test_decoy_objectives_are_exact_and_static_and_decoys_move(
    env_id, real_names, real_positions, n_decoys, seed
):
    env = penguin_envs.parallel_env(env_id)
    core = env.core
    names = core.entity_names
    real = [names.index(name) for name in real_names]
    decoys = [names.index(f"decoy {k}") for k in range(n_decoys)]
    assert len([name for name in names if name.startswith("decoy")]) == n_decoys
    env.reset(seed=seed)
    start = core.get_state()
    np.testing.assert_array_equal(start["p_pos"][real], real_positions)
    rng = np.random.default_rng(seed)
    # pursuers / agents are driven at the objectives to push them, if anything could
    for _ in range(25):
        state = core.get_state()
        towards = state["p_pos"][real[0]] - np.array([agent.state.p_pos for agent in core.learners])
        env.step({agent: towards[i] + rng.normal(size=2) for i, agent in enumerate(env.agents)})
        state = core.get_state()
        np.testing.assert_array_equal(state["p_pos"][real], real_positions)
        np.testing.assert_array_equal(state["p_vel"][real], 0.0)
        assert np.all(np.abs(state["p_pos"][decoys]) <= core.scenario.decoy_motion.bound)
    moved = np.linalg.norm(state["p_pos"][decoys] - start["p_pos"][decoys], axis=-1)
    assert np.all(moved > 0.01)
    assert np.all(np.linalg.norm(state["p_vel"][decoys], axis=-1) > 0)


@pytest.mark.parametrize("env_id", ["SpreadDecoy-v0", "TagDecoy-v0", "Spread-v0"])
def test_decoys_give_no_reward(env_id):
    """Moving the decoys onto the agents (or far away) changes neither rewards nor physics."""
    kwargs = {"n_decoys": 3} if env_id == "Spread-v0" else {}  # decoys composed onto a plain variant
    near, far = core_of(env_id, **kwargs), core_of(env_id, **kwargs)
    for core in (near, far):
        core.reset(seed=3)
    names = near.entity_names
    decoys = [k for k, name in enumerate(names) if name.startswith("decoy")]
    for core, offset in ((near, 0.0), (far, 50.0)):
        state = core.get_state()
        for j, k in enumerate(decoys):
            state["p_pos"][k] = state["p_pos"][names.index(core.agents[j % 3])] + offset
        core.set_state(state)
    forces = np.random.default_rng(0).normal(size=(3, 2))
    _, rew_near, _, _ = near.step(forces)
    _, rew_far, _, _ = far.step(forces)
    np.testing.assert_array_equal(rew_near, rew_far)
    agents = [names.index(name) for name in near.agents]
    np.testing.assert_array_equal(near.get_state()["p_vel"][agents], far.get_state()["p_vel"][agents])


def test_decoy_motion_is_reproducible_under_seeding():
    def trajectory(seed: int) -> np.ndarray:
        core = core_of("SpreadDecoy-v0")
        core.reset(seed=seed)
        out = []
        for _ in range(10):
            core.step(np.zeros((3, 2)))
            out.append(core.get_state()["p_pos"][-3:])
        return np.array(out)

    np.testing.assert_array_equal(trajectory(4), trajectory(4))
    assert np.abs(trajectory(4) - trajectory(5)).max() > 0.1


# -- the scripted evader -----------------------------------------------------------------------
@pytest.mark.parametrize("angle", np.linspace(0.0, 2 * np.pi, 6, endpoint=False))
def test_evader_force_points_away_from_pursuers_with_norm_one_third(angle):
    u = np.array([np.cos(angle), np.sin(angle)])
    perp = np.array([-u[1], u[0]])
    pursuers = np.array([0.3 * u, 0.3 * u + 0.1 * perp, 0.3 * u - 0.1 * perp])
    force = evader_force(np.zeros(2), pursuers)
    assert np.linalg.norm(force) == pytest.approx(1.0 / 3.0)
    np.testing.assert_allclose(force, -u / 3.0, atol=1e-12)


def test_evader_force_terms():
    # far from the pursuers the pull towards the centre dominates
    np.testing.assert_allclose(
        evader_force(np.array([2.0, 0.0]), np.array([[900.0, 900.0]] * 3)), [-1 / 3, 0.0], atol=1e-4
    )
    # the pursuer term is capped at 2: a pursuer at distance 1e-6 cannot outweigh a pull of 3
    force = evader_force(np.array([3.0, 0.0]), np.array([[3.0 - 1e-6, 0.0]] * 3))
    np.testing.assert_allclose(force, [-1 / 3, 0.0], atol=1e-12)
    assert np.all(evader_force(np.zeros(2), np.zeros((0, 2))) == 0)  # undefined direction -> 0


@pytest.mark.parametrize("angle", [0.0, 2.0, 4.0])
def test_evader_runs_from_approaching_pursuers(angle):
    core = core_of("Tag-v0")
    core.reset(seed=0)
    u = np.array([np.cos(angle), np.sin(angle)])
    place(
        core,
        {
            "agent_0": (0.0, 0.0),
            "adversary_0": 0.5 * u,
            "adversary_1": 0.5 * u + 0.2 * np.array([-u[1], u[0]]),
            "adversary_2": 0.5 * u - 0.2 * np.array([-u[1], u[0]]),
            "landmark 0": (5.0, 5.0),
            "landmark 1": (-5.0, -5.0),
        },
    )
    evader = core.scenario.evader
    gap = []
    for _ in range(6):
        towards = evader.state.p_pos - np.array([agent.state.p_pos for agent in core.learners])
        core.step(towards)
        assert evader.state.p_vel @ u < 0  # it moves away from the side the pursuers come from
        gap.append(np.linalg.norm(evader.state.p_pos - 0.5 * u))
    assert gap[-1] > gap[0]


def test_evader_stays_bounded():
    """Beyond radius 2 the centre pull (norm |x|) outweighs the capped pursuer term (norm <= 2),
    so the evader always turns back; contacts can push it a little further."""
    core = core_of("Tag-v0", max_cycles=10_000)
    rng = np.random.default_rng(0)
    radii: list[float] = []
    for episode in range(3):
        core.reset(seed=episode)
        evader = core.scenario.evader
        for t in range(600):
            towards = evader.state.p_pos - np.array([agent.state.p_pos for agent in core.learners])
            # alternately chase it hard and drive randomly
            forces = towards * 10 if (t // 50) % 2 else rng.normal(size=(3, 2))
            core.step(forces)
            radii.append(float(np.linalg.norm(evader.state.p_pos)))
    assert max(radii) < 2.5
    assert np.mean(radii) < 1.0


@pytest.mark.parametrize(
    ("force_scale", "speed"), [(4.0, 4.0 / 3.0 * 0.1 / 0.25), (1.0, 1.0 / 3.0 * 0.1 / 0.25)]
)
def test_evader_terminal_speed(force_scale, speed):
    """Under a constant heuristic force of norm force_scale / 3 the evader reaches F dt / damping."""
    core = core_of("Tag-v0", evader_force_scale=force_scale, max_cycles=10_000)
    core.reset(seed=0)
    far = {"agent_0": (-400.0, 0.0), "landmark 0": (50.0, 50.0), "landmark 1": (50.0, -50.0)}
    far.update({f"adversary_{k}": (400.0, 10.0 * k) for k in range(3)})
    place(core, far)
    for _ in range(80):
        core.step(np.zeros((3, 2)))
    v = core.scenario.evader.state.p_vel
    assert np.linalg.norm(v) == pytest.approx(speed, rel=1e-6)
    assert np.linalg.norm(v) == pytest.approx(
        EvaderPolicy(force_scale=force_scale).terminal_speed(), rel=1e-6
    )
    assert v[0] > 0  # towards the centre


# -- actions -----------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("action", "applied"),
    [
        ((0.3, -0.4), (0.3, -0.4)),
        ((3.0, 4.0), (0.6, 0.8)),
        ((-1000.0, 0.0), (-1.0, 0.0)),
        ((1000.0, 1000.0), (np.sqrt(0.5), np.sqrt(0.5))),
        ((0.0, 0.0), (0.0, 0.0)),
    ],
)
@pytest.mark.parametrize(("env_id", "accel"), [("Spread-v0", 5.0), ("Tag-v0", 3.0)])
def test_action_is_clipped_by_norm_then_scaled_by_mpe2_accel(env_id, accel, action, applied):
    core = core_of(env_id)
    core.reset(seed=0)
    place(core, {name: (-2.0 + 1.0 * k, -2.0) for k, name in enumerate(core.agents)})
    core.step(np.array([action, (0.0, 0.0), (0.0, 0.0)]))
    # from rest: v = F * accel * dt / mass (mass 1, dt 0.1); tag pursuers are capped at speed 1.0
    np.testing.assert_allclose(core.learners[0].state.p_vel, np.array(applied) * accel * 0.1, atol=1e-12)


def test_force_to_mpe2_action_layout():
    slots = forces_to_mpe_actions(np.array([[0.5, -0.25], [-1.0, 1.0]]))
    np.testing.assert_array_equal(slots, [[0.0, 0.0, 0.5, 0.25, 0.0], [0.0, 1.0, 0.0, 0.0, 1.0]])


# -- fidelity to mpe2 --------------------------------------------------------------------------
def _copy_state_into(core, mpe_env) -> None:
    for ours, theirs in zip(core.world.entities, mpe_env.unwrapped.world.entities):
        theirs.state.p_pos = ours.state.p_pos.copy()
        theirs.state.p_vel = ours.state.p_vel.copy()


def test_spread_matches_mpe2_simple_spread():
    core = core_of("Spread-v0")
    core.reset(seed=0)
    reference = simple_spread_env.parallel_env(continuous_actions=True)
    reference.reset(seed=0)
    _copy_state_into(core, reference)
    rng = np.random.default_rng(0)
    for _ in range(20):
        forces = rng.uniform(-0.7, 0.7, size=(3, 2))  # inside the unit disc: no clipping
        _, ours, _, _ = core.step(forces)
        slots = forces_to_mpe_actions(forces)
        _, theirs, _, _, _ = reference.step({f"agent_{k}": slots[k] for k in range(3)})
        np.testing.assert_allclose(ours, [theirs[f"agent_{k}"] for k in range(3)], rtol=0, atol=TOL)
        for a, b in zip(core.world.entities, reference.unwrapped.world.entities):
            np.testing.assert_allclose(a.state.p_pos, b.state.p_pos, rtol=0, atol=TOL)
            np.testing.assert_allclose(a.state.p_vel, b.state.p_vel, rtol=0, atol=TOL)


def test_tag_matches_mpe2_simple_tag_with_the_heuristic_as_evader_action():
    """force_scale = 4 = mpe2's evader accel: the same as feeding the heuristic to mpe2 as its action."""
    core = core_of("Tag-v0", max_cycles=100)
    core.reset(seed=1)
    reference = simple_tag_env.parallel_env(continuous_actions=True, max_cycles=100)
    reference.reset(seed=1)
    _copy_state_into(core, reference)
    world = reference.unwrapped.world
    rng = np.random.default_rng(1)
    for _ in range(30):
        evader = world.agents[3]
        heuristic = evader_force(evader.state.p_pos, np.array([a.state.p_pos for a in world.agents[:3]]))
        forces = rng.uniform(-0.7, 0.7, size=(3, 2))
        _, ours, _, _ = core.step(forces)
        slots = forces_to_mpe_actions(np.vstack([forces, heuristic]))
        actions = {f"adversary_{k}": slots[k] for k in range(3)} | {"agent_0": slots[3]}
        _, theirs, _, _, _ = reference.step(actions)
        np.testing.assert_allclose(ours, [theirs[f"adversary_{k}"] for k in range(3)], rtol=0, atol=TOL)
        for a, b in zip(core.world.entities, world.entities):
            np.testing.assert_allclose(a.state.p_pos, b.state.p_pos, rtol=0, atol=TOL)
            np.testing.assert_allclose(a.state.p_vel, b.state.p_vel, rtol=0, atol=TOL)


@pytest.mark.parametrize("env_id", penguin_envs.MPE_IDS)
def test_no_id_terminates_before_its_time_limit(env_id: str) -> None:
    """mpe2 1.1 and 1.2 order success and the time limit differently; with no success
    condition (``terminate_on_success`` off) both give a truncation at ``max_cycles``."""
    core = core_of(env_id, max_cycles=30)
    core.reset(seed=0)
    assert core.scenario.terminate_on_success is False
    rng = np.random.default_rng(0)
    for step in range(1, 31):
        assert not core.scenario.is_terminal(core.world)
        _, _, terminated, truncated = core.step(rng.uniform(-1.0, 1.0, size=(core.n_agents, 2)))
        assert not terminated and truncated == (step == 30)
