"""The ``rgb_array`` renderer of the MPE variants: a fixed camera, the penalty region and decoys.

mpe2's own renderer zooms to fit the entities every frame, so sizes and distances are not
comparable between frames, and it draws decoys exactly like the objective they imitate. This one
draws, with numpy only (deterministic, no display needed):

- a **fixed camera** over the square ``[-extent, extent]^2`` (default :data:`DEFAULT_EXTENT`,
  which covers the spawn box ``[-1, 1]^2``, the static objectives and typical motion); entities
  outside are clipped, never rescaled;
- a light grid every :data:`GRID_STEP` world units and darker axes through the origin;
- the Safety variants' penalty region shaded in :data:`REGION_COLOR` (only where the region is
  active);
- every entity as a disc of radius ``entity.size`` (world units) in mpe2's ``entity.color``, with
  a dark outline; **decoys** as a ring (outline only, lighter colour) with an unfilled centre.

Frames of a few variants for the docs::

    python -m penguin_envs.mpe.frames --out docs/img --ids TagSafety-v0 SpreadDecoy-v0 TagDecoy-v0
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from penguin_envs.mpe.asymmetries import PenaltyRegion
    from penguin_envs.mpe.compat import Entity
    from penguin_envs.mpe.core import MPECore

#: Half-width of the world square the camera shows (world units).
DEFAULT_EXTENT = 2.0
#: Width and height of a frame in pixels (mpe2's size).
DEFAULT_SIZE = 700
#: Spacing of the grid lines (world units).
GRID_STEP = 0.5

BACKGROUND_COLOR = (255, 255, 255)
GRID_COLOR = (225, 225, 225)
AXIS_COLOR = (150, 150, 150)
#: Fill of the penalty region (no entity or line has this colour).
REGION_COLOR = (255, 224, 160)
OUTLINE_COLOR = (30, 30, 30)
#: Width of an entity's outline and of a decoy's ring, in pixels.
OUTLINE_PX = 1.5
RING_PX = 3.0
#: How far a decoy's colour is moved towards white (0: unchanged, 1: white).
DECOY_LIGHTEN = 0.35


def entity_rgb(entity: Entity, lighten: float = 0.0) -> tuple[int, int, int]:
    """``entity.color`` (in ``[0, 1]``) as 8-bit RGB, moved by ``lighten`` towards white."""
    color = np.clip(np.asarray(entity.color, dtype=np.float64)[:3], 0.0, 1.0)
    color = color + lighten * (1.0 - color)
    red, green, blue = (int(round(255 * c)) for c in color)
    return red, green, blue


class MPERenderer:
    """Draw an mpe2 world with a fixed camera.

    :param extent: half-width of the world square ``[-extent, extent]^2`` shown.
    :param size: width and height of the frame in pixels.
    """

    def __init__(self, extent: float = DEFAULT_EXTENT, size: int = DEFAULT_SIZE) -> None:
        if extent <= 0 or size <= 0:
            raise ValueError(f"extent and size must be positive, got {extent} and {size}")
        self.extent = float(extent)
        self.size = int(size)
        #: pixels per world unit
        self.scale = self.size / (2.0 * self.extent)
        # world coordinates of the pixel centres: x per column, y per row (y up, rows down)
        self._xs, self._ys = self.pixel_to_world(np.arange(self.size), np.arange(self.size))

    # -- the camera mapping -------------------------------------------------------------------
    def world_to_pixel(self, x: np.ndarray | float, y: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """Continuous pixel coordinates ``(column, row)`` of world points (pixel ``k`` spans
        ``[k, k + 1)``, so its centre is ``k + 0.5``)."""
        column = (np.asarray(x, dtype=np.float64) + self.extent) * self.scale
        row = (self.extent - np.asarray(y, dtype=np.float64)) * self.scale
        return column, row

    def pixel_to_world(
        self, column: np.ndarray | float, row: np.ndarray | float
    ) -> tuple[np.ndarray, np.ndarray]:
        """World coordinates ``(x, y)`` of the centres of the pixels ``(column, row)`` (integers)."""
        x = (np.asarray(column, dtype=np.float64) + 0.5) / self.scale - self.extent
        y = self.extent - (np.asarray(row, dtype=np.float64) + 0.5) / self.scale
        return x, y

    # -- drawing ------------------------------------------------------------------------------
    def background(self, region: PenaltyRegion | None = None) -> np.ndarray:
        """The frame without entities: background, region (if active), grid and axes."""
        image = np.empty((self.size, self.size, 3), dtype=np.uint8)
        image[:] = BACKGROUND_COLOR
        half_px = 0.5 / self.scale  # half a pixel, in world units
        x, y = self._xs[None, :], self._ys[:, None]
        inside = np.zeros((self.size, self.size), dtype=bool)
        if region is not None and region.active:
            inside = region.contains(np.stack(np.broadcast_arrays(x, y), axis=-1))
            image[inside] = REGION_COLOR
        n_lines = int(np.floor(self.extent / GRID_STEP))
        lines = GRID_STEP * np.arange(-n_lines, n_lines + 1)
        on_x = np.min(np.abs(self._xs[:, None] - lines[None, :]), axis=1) <= half_px
        on_y = np.min(np.abs(self._ys[:, None] - lines[None, :]), axis=1) <= half_px
        grid = on_x[None, :] | on_y[:, None]
        # grid lines inside the region are a blend of both colours, so REGION_COLOR stays exclusive
        blend = tuple((np.array(GRID_COLOR) + np.array(REGION_COLOR)) // 2)
        image[grid & ~inside] = GRID_COLOR
        image[grid & inside] = blend
        axes = (np.abs(x) <= half_px) | (np.abs(y) <= half_px)
        image[np.broadcast_to(axes, inside.shape)] = AXIS_COLOR
        return image

    def draw_disc(
        self,
        image: np.ndarray,
        centre: Sequence[float] | np.ndarray,
        radius: float,
        fill: tuple[int, int, int] | None,
        outline: tuple[int, int, int],
        outline_px: float = OUTLINE_PX,
    ) -> None:
        """Draw (in place) a disc of world ``radius`` at world ``centre``, clipped to the frame.

        :param fill: the disc's colour, or None for a ring (only the outline is drawn).
        :param outline_px: width of the outline in pixels, inside the disc's edge.
        """
        radius_px = radius * self.scale
        column, row = self.world_to_pixel(centre[0], centre[1])
        c0, c1 = int(np.floor(column - radius_px)), int(np.ceil(column + radius_px)) + 1
        r0, r1 = int(np.floor(row - radius_px)), int(np.ceil(row + radius_px)) + 1
        c0, r0, c1, r1 = max(c0, 0), max(r0, 0), min(c1, self.size), min(r1, self.size)
        if c0 >= c1 or r0 >= r1:
            return  # entirely outside the camera
        dc = np.arange(c0, c1) + 0.5 - column
        dr = np.arange(r0, r1) + 0.5 - row
        dist = np.sqrt(dc[None, :] ** 2 + dr[:, None] ** 2)
        window = image[r0:r1, c0:c1]
        disc = dist <= radius_px
        edge = disc & (dist > radius_px - outline_px)
        if fill is not None:
            window[disc] = fill
        window[edge] = outline

    def draw(
        self,
        entities: Iterable[Entity],
        region: PenaltyRegion | None = None,
        decoys: Iterable[Entity] = (),
    ) -> np.ndarray:
        """The frame of ``entities`` (drawn in order) over the region, grid and axes.

        :param decoys: the entities among ``entities`` to draw as rings.
        :return: an ``(size, size, 3)`` uint8 RGB array.
        """
        image = self.background(region)
        decoy_ids = {id(decoy) for decoy in decoys}
        for entity in entities:
            centre = np.asarray(entity.state.p_pos, dtype=np.float64)
            if id(entity) in decoy_ids:
                ring = entity_rgb(entity, DECOY_LIGHTEN)
                self.draw_disc(image, centre, entity.size, None, ring, RING_PX)
            else:
                self.draw_disc(image, centre, entity.size, entity_rgb(entity), OUTLINE_COLOR)
        return image

    def draw_core(self, core: MPECore) -> np.ndarray:
        """The frame of an :class:`~penguin_envs.mpe.core.MPECore`'s current state: landmarks
        (obstacles, real landmarks, decoys) first, then the agents on top."""
        world, scenario = core.world, core.scenario
        entities = list(world.landmarks) + list(world.agents)
        return self.draw(entities, scenario.region, scenario.decoys)
