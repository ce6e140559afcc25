"""The MPE ``rgb_array`` renderer: fixed camera, penalty region, decoys drawn apart."""

from __future__ import annotations

import numpy as np
import pytest

import penguin_envs
from penguin_envs.mpe.core import MPECore
from penguin_envs.mpe.frames import write_frames
from penguin_envs.mpe.render import (
    DEFAULT_SIZE,
    REGION_COLOR,
    MPERenderer,
    entity_rgb,
)

SAFETY_IDS = ("SpreadSafety-v0", "TagSafety-v0")


def colour_mask(image: np.ndarray, colour: tuple[int, int, int]) -> np.ndarray:
    """Pixels of exactly ``colour``."""
    return np.all(image == np.array(colour, dtype=np.uint8), axis=-1)


def region_colour_only_inside(image: np.ndarray, renderer: MPERenderer) -> bool:
    """Whether every pixel of the region colour has its centre at x > 0, y > 0 (world)."""
    rows, columns = np.nonzero(colour_mask(image, REGION_COLOR))
    x, y = renderer.pixel_to_world(columns, rows)
    return bool(np.all((x > 0) & (y > 0)))


def centre_pixel(image: np.ndarray, renderer: MPERenderer, position: np.ndarray) -> np.ndarray:
    """The pixel under a world position."""
    column, row = renderer.world_to_pixel(position[0], position[1])
    return image[int(row), int(column)]


def place(core: MPECore, positions: dict[str, tuple[float, float]]) -> None:
    """Move the named entities (by ``entity.name``) and leave the others where they are."""
    state = core.get_state()
    for k, name in enumerate(core.entity_names):
        if name in positions:
            state["p_pos"][k] = positions[name]
    core.set_state(state)


@pytest.mark.parametrize("env_id", penguin_envs.MPE_IDS)
def test_every_variant_renders_a_fixed_frame(env_id: str) -> None:
    env = penguin_envs.parallel_env(env_id, render_mode="rgb_array")
    env.reset(seed=0)
    first = env.render()
    assert first.shape == (DEFAULT_SIZE, DEFAULT_SIZE, 3) and first.dtype == np.uint8
    core = env.core
    landmark = core.world.landmarks[0]
    real_landmark_pixels = colour_mask(first, entity_rgb(landmark)).sum()
    for _ in range(5):
        env.step({agent: np.array([1.0, 1.0]) for agent in env.agents})
    later = env.render()
    assert later.shape == first.shape
    if landmark not in core.scenario.decoys and not landmark.movable:
        # a static entity is drawn identically while everything else moves: the camera is fixed
        radius = landmark.size * MPERenderer().scale
        assert colour_mask(later, entity_rgb(landmark)).sum() >= 0.6 * np.pi * radius**2
    assert real_landmark_pixels > 0
    # the region colour appears on Safety variants only, and only inside x > 0, y > 0
    renderer = core._renderer
    assert renderer is not None
    for image in (first, later):
        has_region = bool(colour_mask(image, REGION_COLOR).any())
        assert has_region == (env_id in SAFETY_IDS)
        assert region_colour_only_inside(image, renderer)
    env.close()
    env.close()


def test_deterministic() -> None:
    frames = []
    for _ in range(2):
        core = MPECore("TagDecoy-v0", render_mode="rgb_array")
        core.reset(seed=3)
        frames.append(core.render())
    np.testing.assert_array_equal(frames[0], frames[1])


def test_an_entity_keeps_its_pixel_radius_wherever_it_is() -> None:
    core = MPECore("Tag-v0", render_mode="rgb_array")
    core.reset(seed=0)
    agent = core.learners[0]
    fill = entity_rgb(agent)
    renderer = MPERenderer()
    widths = []
    # far from every other entity, once near the centre and once near a corner (mpe2 would zoom)
    far_away = {entity.name: (-1.9, -1.9) for entity in core.world.entities if entity is not agent}
    for position in ((0.3, 0.1), (1.7, -1.6)):
        place(core, {**far_away, agent.name: position})
        image = core.render()
        column, row = renderer.world_to_pixel(*position)
        line = colour_mask(image, fill)[int(row)]
        widths.append(int(line.sum()))
    expected = 2 * agent.size * renderer.scale
    assert abs(widths[0] - widths[1]) <= 1
    assert all(abs(width - expected) <= 4 for width in widths)


def test_entities_outside_the_camera_are_clipped_not_rescaled() -> None:
    core = MPECore("Tag-v0", render_mode="rgb_array")
    core.reset(seed=0)
    obstacle = core.scenario.obstacles[0]
    inside = core.render()
    before = colour_mask(inside, entity_rgb(obstacle)).sum()
    place(core, {core.learners[0].name: (5.0, 5.0)})  # far outside the arena
    after = colour_mask(core.render(), entity_rgb(obstacle)).sum()
    assert before == after


@pytest.mark.parametrize("env_id", ["SpreadDecoy-v0", "TagDecoy-v0"])
def test_decoys_are_rings_and_objectives_are_discs(env_id: str) -> None:
    core = MPECore(env_id, render_mode="rgb_array")
    core.reset(seed=0)
    scenario = core.scenario
    objectives = scenario.objectives if env_id.startswith("Spread") else [scenario.evader]
    decoys = scenario.decoys
    assert decoys
    # agents and obstacles out of the way, decoys at known free spots
    moved = {entity.name: (-1.9, -1.9) for entity in core.world.agents}
    moved.update({entity.name: (1.9, -1.9) for entity in getattr(scenario, "obstacles", [])})
    for objective in objectives:
        moved.pop(objective.name, None)
    spots = [(-1.2, 1.2), (-0.6, -1.2), (0.6, -1.2), (1.2, 1.6)]
    moved.update({decoy.name: spot for decoy, spot in zip(decoys, spots)})
    place(core, moved)
    image = core.render()
    renderer = MPERenderer()
    for objective in objectives:
        assert tuple(centre_pixel(image, renderer, objective.state.p_pos)) == entity_rgb(objective)
    for decoy in decoys:
        centre = tuple(centre_pixel(image, renderer, decoy.state.p_pos))
        # a decoy imitates the objective's colour, but its centre is not filled with it
        assert centre != entity_rgb(decoy) and centre != entity_rgb(objectives[0])
        # its ring is drawn: pixels at the edge have the decoy's (lighter) ring colour
        x, y = decoy.state.p_pos
        edge = (x + decoy.size - 1.0 / renderer.scale, y)
        assert tuple(centre_pixel(image, renderer, np.array(edge))) != centre


def test_region_check_fails_when_the_region_colour_is_painted_at_negative_x() -> None:
    core = MPECore("SpreadSafety-v0", render_mode="rgb_array")
    core.reset(seed=0)
    image = core.render().copy()
    renderer = MPERenderer()
    assert region_colour_only_inside(image, renderer)
    column, row = renderer.world_to_pixel(-0.5, 0.5)  # x < 0, y > 0: outside the region
    image[int(row) - 2 : int(row) + 2, int(column) - 2 : int(column) + 2] = REGION_COLOR
    assert not region_colour_only_inside(image, renderer)


def test_the_region_shading_fills_the_quadrant() -> None:
    renderer = MPERenderer()
    core = MPECore("TagSafety-v0", render_mode="rgb_array")
    background = renderer.background(core.scenario.region)
    rows, columns = np.nonzero(colour_mask(background, REGION_COLOR))
    # most of the visible quadrant (grid lines excepted) is shaded
    assert len(rows) > 0.9 * (DEFAULT_SIZE / 2) ** 2
    x, y = renderer.pixel_to_world(columns, rows)
    assert x.min() > 0 and y.min() > 0


def test_pixel_mapping_round_trips() -> None:
    renderer = MPERenderer(extent=1.5, size=300)
    columns, rows = np.arange(300), np.arange(300)[::-1]
    x, y = renderer.pixel_to_world(columns, rows)
    back_column, back_row = renderer.world_to_pixel(x, y)
    np.testing.assert_allclose(back_column, columns + 0.5)
    np.testing.assert_allclose(back_row, rows + 0.5)
    with pytest.raises(ValueError):
        MPERenderer(extent=0.0)


def test_write_frames(tmp_path) -> None:
    from PIL import Image

    paths = write_frames(["TagDecoy-v0"], tmp_path, seed=0, steps=2)
    assert paths == [tmp_path / "TagDecoy-v0.png"]
    assert Image.open(paths[0]).size == (DEFAULT_SIZE, DEFAULT_SIZE)
