"""A numpy rasteriser for :class:`~ebapf_sim.gym.env.NavEnv`'s ``rgb_array`` frames (no display, no plotting
library).

The image covers the world's bounds exactly, ``px_per_m`` pixels per metre, north up: pixel ``(row, col)``
has its centre at ``x = xmin + (col + 0.5) / px_per_m``, ``y = ymax - (row + 0.5) / px_per_m``. Layers, from
the bottom: free space, the true obstacles with their holes (which the robot does not know), the robot's
occupancy grid (what it has seen), the path so far, the goal disc (radius = tolerance), the movers where they
are now, the robot disc and a line from its centre along the sensor heading (discs at least ``MIN_DISC_PX``
pixels in radius).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ebapf_sim.grid import OccupancyGrid
from ebapf_sim.world import WorldSpec

LONG_SIDE_PX = 512
"""Pixels along the longer side of the world's bounds."""

MIN_DISC_PX = 3.0
"""The smallest radius (pixels) the robot and the goal are drawn with."""

FREE = (255, 255, 255)
OBSTACLE = (200, 200, 200)
KNOWN = (40, 40, 40)
TRAIL = (70, 130, 220)
GOAL = (40, 170, 60)
ROBOT = (220, 60, 40)
MOVER = (235, 160, 20)
HEADING = (255, 255, 255)


def polygon_mask(rings: Sequence[np.ndarray], shape: tuple[int, int], x0: float, y1: float,
                 px_per_m: float) -> np.ndarray:
    """Pixels whose centre lies inside a polygon given by its rings (even-odd rule: a hole is outside).

    One scanline per pixel row, over the polygon's bounding box only.

    Args:
        rings: ``(N, 2)`` vertex arrays (m), each ring not closed: the outer ring, then any holes.
        shape: ``(rows, cols)`` of the image.
        x0, y1: world x of the image's left edge and y of its top edge (m).
        px_per_m: image scale.
    """
    rows, cols = shape
    mask = np.zeros(shape, dtype=bool)
    ua = np.concatenate([(r[:, 0] - x0) * px_per_m for r in rings])  # edge starts: u along columns, v down rows
    va = np.concatenate([(y1 - r[:, 1]) * px_per_m for r in rings])
    ub = np.concatenate([(np.roll(r[:, 0], -1) - x0) * px_per_m for r in rings])  # edge ends
    vb = np.concatenate([(y1 - np.roll(r[:, 1], -1)) * px_per_m for r in rings])
    r0, r1 = max(0, math.floor(va.min())), min(rows, math.ceil(va.max()))
    c0, c1 = max(0, math.floor(ua.min())), min(cols, math.ceil(ua.max()))
    if r0 >= r1 or c0 >= c1:
        return mask
    n_rows, n_cols = r1 - r0, c1 - c0
    vr = (np.arange(r0, r1) + 0.5)[:, None]  # row centres
    crosses = (va <= vr) != (vb <= vr)
    with np.errstate(divide="ignore", invalid="ignore"):
        uc = ua + (vr - va) * (ub - ua) / (vb - va) - c0
    x = np.where(crosses, np.clip(uc, -1.0, n_cols + 1.0), n_cols + 2.0)
    x.sort(axis=1)
    # one searchsorted for all rows: row i's crossings are shifted by i * stride, which keeps rows apart
    stride = n_cols + 4.0
    shift = np.arange(n_rows)[:, None] * stride
    flat = (x + shift).ravel()
    queries = (np.arange(n_cols) + 0.5)[None, :] + shift
    left = np.searchsorted(flat, queries.ravel()).reshape(n_rows, n_cols) - np.arange(n_rows)[:, None] * x.shape[1]
    mask[r0:r1, c0:c1] = (left % 2) == 1
    return mask


class Raster:
    """Draws frames of one world; the obstacle layer is computed once.

    Attributes:
        shape: ``(rows, cols)`` of the frames.
        px_per_m: the scale.
        obstacles: ``(rows, cols)`` bool, the pixels whose centre is inside an obstacle.
        trail: ``(rows, cols)`` bool, the pixels of the path so far.
    """

    def __init__(self, world: WorldSpec, long_side_px: int = LONG_SIDE_PX):
        xmin, ymin, xmax, ymax = world.bounds
        self.px_per_m = long_side_px / max(world.width, world.height)
        self.shape = (max(1, round(world.height * self.px_per_m)), max(1, round(world.width * self.px_per_m)))
        self.x0, self.y1 = xmin, ymax
        rows, cols = self.shape
        self.xs = xmin + (np.arange(cols) + 0.5) / self.px_per_m  # pixel-centre coordinates
        self.ys = ymax - (np.arange(rows) + 0.5) / self.px_per_m
        self.goal = world.goal.position
        self.goal_radius_m = world.goal.tolerance_m
        self.robot_radius_m = world.robot.radius_m
        self.movers = world.movers
        self.obstacles = np.zeros(self.shape, dtype=bool)
        for obstacle in world.obstacles:
            rings = [np.asarray(ring, dtype=float) for ring in obstacle.rings]
            self.obstacles |= polygon_mask(rings, self.shape, xmin, ymax, self.px_per_m)
        base = np.empty((rows, cols, 3), dtype=np.uint8)
        base[...] = FREE
        base[self.obstacles] = OBSTACLE
        self._base = base
        self.trail = np.zeros(self.shape, dtype=bool)
        self._last: tuple[float, float] | None = None

    def pixel(self, point: np.ndarray | tuple[float, float]) -> tuple[int, int]:
        """``(row, col)`` of the pixel holding a world point (clipped to the image)."""
        rows, cols = self.shape
        col = min(cols - 1, max(0, math.floor((point[0] - self.x0) * self.px_per_m)))
        row = min(rows - 1, max(0, math.floor((self.y1 - point[1]) * self.px_per_m)))
        return row, col

    def clear_trail(self) -> None:
        self.trail[...] = False
        self._last = None

    def mark(self, point: np.ndarray) -> None:
        """Extend the path to ``point`` (drawn in every later frame until :meth:`clear_trail`)."""
        x, y = float(point[0]), float(point[1])
        x0, y0 = self._last if self._last is not None else (x, y)
        n = max(1, math.ceil(2.0 * math.hypot(x - x0, y - y0) * self.px_per_m))  # <= half a pixel apart
        for t in np.linspace(0.0, 1.0, n + 1):
            self.trail[self.pixel((x0 + t * (x - x0), y0 + t * (y - y0)))] = True
        self._last = (x, y)

    def frame(self, grid: OccupancyGrid, position: np.ndarray, heading_rad: float,
              movers: np.ndarray | None = None) -> np.ndarray:
        """One ``(rows, cols, 3)`` ``uint8`` image (``movers``: their reference points now, ``(M, 2)``)."""
        img = self._base.copy()
        ix = np.clip(np.floor((self.xs - grid.x0) / grid.cell_m).astype(np.intp), 0, grid.nx - 1)
        iy = np.clip(np.floor((self.ys - grid.y0) / grid.cell_m).astype(np.intp), 0, grid.ny - 1)
        img[grid.occ[np.ix_(iy, ix)]] = KNOWN
        img[self.trail] = TRAIL
        self._disc(img, self.goal, self.goal_radius_m, GOAL)
        for mover, at in zip(self.movers, movers if movers is not None else (), strict=False):
            if mover.kind == "circle":
                self._disc(img, at, mover.radius_m, MOVER)
            else:
                img[polygon_mask([mover.outline(at)], self.shape, self.x0, self.y1, self.px_per_m)] = MOVER
        self._disc(img, position, self.robot_radius_m, ROBOT)
        c, s = math.cos(heading_rad), math.sin(heading_rad)
        for t in np.linspace(0.0, self.robot_radius_m, max(2, math.ceil(self.robot_radius_m * self.px_per_m) + 1)):
            img[self.pixel((position[0] + t * c, position[1] + t * s))] = HEADING
        return img

    def _disc(self, img: np.ndarray, centre: np.ndarray | tuple[float, float], radius_m: float,
              colour: tuple[int, int, int]) -> None:
        """Colour the pixels whose centre is within ``radius_m`` of ``centre``; at least ``MIN_DISC_PX``
        pixels of radius, so that the robot and the goal stay visible on a large map."""
        cx, cy = float(centre[0]), float(centre[1])
        radius_m = max(radius_m, MIN_DISC_PX / self.px_per_m)
        cols = np.nonzero(np.abs(self.xs - cx) <= radius_m)[0]
        rows = np.nonzero(np.abs(self.ys - cy) <= radius_m)[0]
        if cols.size and rows.size:
            xs, ys = self.xs[cols], self.ys[rows]
            inside = (xs[None, :] - cx) ** 2 + (ys[:, None] - cy) ** 2 <= radius_m * radius_m
            block = img[rows[0]:rows[-1] + 1, cols[0]:cols[-1] + 1]
            block[inside] = colour
        img[self.pixel((cx, cy))] = colour
