"""How a recording looks: entity paths, colours, arrow and surface scales, viridis, field-image sub-grids.

Pure numpy (no rerun): the recorder, the step buffer and the blueprint draw with these.
"""

from __future__ import annotations

import math
import re

import numpy as np

APP_ID = "ebapf_sim"
"""The application id of every recording."""
U_MAX_J = 30.0
"""Top of the potential's colour range (J) until the first field image sets it (and when the start's
potential is not finite); higher values are clipped."""
FORCE_M_PER_N = 0.5
"""Length of a force arrow per newton (m/N)."""
FORCE_MAX_M = 2.0
"""Longest force arrow (m); stronger forces are drawn at this length."""
GRADIENT_REF_N = 2.0
"""A -grad U arrow is full length (0.8 x the arrow spacing) at this |F| (N), shorter below it."""
GRADIENT_ARROWS_PER_SIDE = 25
SURFACE_VERTICES_PER_SIDE = 64
SURFACE_HEIGHT_FRAC = 0.4
"""Height of the surface at ``u_max``, as a fraction of the world's larger side."""

ENTITY_PATHS: dict[str, str] = {
    "bounds": "world/bounds", "obstacles": "world/obstacles", "start": "world/start", "goal": "world/goal",
    "robot": "robot", "path": "robot/path", "scan": "robot/scan", "hits": "robot/scan/hits",
    "f_att": "robot/forces/attractive", "f_rep": "robot/forces/repulsive", "f_src": "robot/forces/source",
    "f_total": "robot/forces/total",
    "distance_to_goal": "metrics/distance_to_goal", "speed": "metrics/speed", "force": "metrics/force",
    "clearance": "metrics/clearance",
    "occupancy": "map/occupancy", "potential": "field/potential", "gradient": "field/gradient",
    "surface": "field/surface", "surface_robot": "field/surface/robot",
    "sources": "sources", "source_radius": "sources/radius", "events": "events", "movers": "world/movers",
}
"""Every entity the recorder writes, relative to its entity root (``movers``: ``/world/movers/K``, one
entity per mover). In a ``[[robots]]`` world robot ``K``'s root is ``robots/K`` and
:func:`entity_path` maps its entities to ``/robots/K/...``: see :data:`FLEET_ROOT`."""

FLEET_ROOT = re.compile(r"(?:(.+)/)?robots/\d+")
"""Entity roots of the robots of a ``[[robots]]`` world. Under such a root the robot's own entities drop
their ``robot`` level (``/robots/K``, ``/robots/K/path``, ``/robots/K/scan``, ``/robots/K/forces/total``),
its start and goal drop ``world`` (``/robots/K/start``), the rest keep their paths below the root
(``/robots/K/map/occupancy``, ``/robots/K/metrics/speed``, ``/robots/K/field/potential``,
``/robots/K/sources``, ``/robots/K/events``), and the scene's ``bounds``, ``obstacles`` and ``movers``
stay at ``/world`` (each under the recording's own root, if any: ``/ebapf/robots/K`` in a ``compare``
recording)."""
SCENE_KEYS = ("bounds", "obstacles", "movers")

METRICS = ("distance_to_goal", "speed", "force", "clearance")
METRIC_LABELS = {"distance_to_goal": "distance to goal (m)", "speed": "speed (m/s)", "force": "|F| (N)",
                 "clearance": "clearance (m)"}
FORCES = ("f_att", "f_rep", "f_src", "f_total")
C_CONTROLLER = (80, 200, 255, 255)  # a controller's own drawings (``ControlTrace.viz``)
FLIPPED = ("world", "map", "field", "robot", "sources", "controller")

# Colours (RGBA).
C_BOUNDS = (150, 150, 150, 255)
C_OBSTACLE = (255, 255, 255, 255)
C_START = (120, 190, 255, 255)
C_GOAL = (60, 220, 90, 255)
C_ROBOT = (255, 140, 0, 255)
C_RAY = (120, 170, 255, 60)
C_HIT = (255, 90, 60, 255)
C_FORCE = {"f_att": (60, 220, 90, 255), "f_rep": (255, 70, 70, 255), "f_src": (230, 60, 230, 255),
           "f_total": (255, 255, 255, 255)}
C_SOURCE = (230, 60, 230, 255)
C_METRIC = {"distance_to_goal": (60, 220, 90, 255), "speed": (255, 210, 40, 255), "force": (120, 170, 255, 255),
            "clearance": (255, 90, 60, 255)}
C_OCCUPIED = (230, 0, 0, 255)
C_MOVER = (255, 200, 60, 255)
C_GRADIENT = (255, 255, 255, 150)
ROOT_COLOURS = ((255, 140, 0, 255), (80, 200, 255, 255), (240, 80, 200, 255), (140, 230, 90, 255))

# matplotlib's viridis at 0, 0.1, ..., 1 (the viewer's "viridis"), for the surface's vertex colours.
_VIRIDIS = np.array([[68, 1, 84], [72, 36, 117], [65, 68, 135], [53, 95, 141], [42, 120, 142], [33, 145, 140],
                     [34, 168, 132], [68, 191, 112], [122, 209, 81], [189, 223, 38], [253, 231, 37]], np.float32)


def entity_path(key: str, root: str = "") -> str:
    """The absolute entity path of ``key`` (a key of :data:`ENTITY_PATHS`) under ``root``
    (a :data:`FLEET_ROOT` maps as documented there)."""
    rel = ENTITY_PATHS[key]
    fleet = FLEET_ROOT.fullmatch(root) if root else None
    if fleet:
        if key in SCENE_KEYS:
            return join_path(fleet.group(1) or "", rel)
        if rel == "robot":
            return "/" + root
        for top in ("robot/", "world/"):
            if rel.startswith(top):
                rel = rel[len(top):]
    return join_path(root, rel)


def join_path(root: str, rel: str) -> str:
    return f"/{root}/{rel}" if root else f"/{rel}"


def force_arrows(forces: np.ndarray) -> np.ndarray:
    """Arrow vectors (m) of forces (N): :data:`FORCE_M_PER_N` m per N, at most :data:`FORCE_MAX_M` long."""
    f = np.asarray(forces, np.float64) * FORCE_M_PER_N
    n = np.hypot(f[:, 0], f[:, 1])
    scale = np.where(n > FORCE_MAX_M, FORCE_MAX_M / np.where(n > 0, n, 1.0), 1.0)
    return f * scale[:, None]


class FieldGeometry:
    """Sub-grids of one field-image shape, computed once: arrow origins, surface vertices, triangles.

    Args:
        shape: ``(ny, nx)`` of the images.
        x0, y0, cell: the grid's origin and cell size (m).
        u_max: the top of the potential range (J); sets the surface's height scale.
    """

    def __init__(self, shape: tuple[int, int], x0: float, y0: float, cell: float, u_max: float):
        ny, nx = shape
        self.key = (tuple(shape), x0, y0, cell)
        self.x0, self.y0, self.cell, self.shape = x0, y0, cell, (ny, nx)
        a = max(1, math.ceil(max(nx, ny) / GRADIENT_ARROWS_PER_SIDE))
        self.arrow_rows = (slice(a // 2, None, a), slice(a // 2, None, a))
        self.arrow_length = 0.8 * a * cell
        self.arrow_origins = _cell_centres(np.arange(a // 2, ny, a), np.arange(a // 2, nx, a), x0, y0, cell)
        st = max(1, math.ceil(max(nx, ny) / SURFACE_VERTICES_PER_SIDE))
        self.surface_rows = (slice(None, None, st), slice(None, None, st))
        iy, ix = np.arange(0, ny, st), np.arange(0, nx, st)
        self.surface_xy = _cell_centres(iy, ix, x0, y0, cell).astype(np.float32)
        self._flat_surface = np.column_stack([self.surface_xy, np.zeros(self.surface_xy.shape[0], np.float32)])
        self.triangles = grid_triangles(iy.size, ix.size)
        self.z_per_level = SURFACE_HEIGHT_FRAC * max(nx, ny) * cell / 255.0  # height of one u8 level (m)

    def arrow_samples(self, image: np.ndarray) -> np.ndarray:
        """The samples of an image ``(ny, nx)`` at the arrow sub-grid (a copy)."""
        return image[self.arrow_rows].copy()

    def arrow_vectors(self, fx: np.ndarray, fy: np.ndarray) -> np.ndarray:
        """-grad U arrows from its :meth:`arrow_samples` ``(fx, fy)`` (``(..., rows, cols)``; several stacked):
        ``(..., arrows, 2)``, length ``arrow_length * min(1, |F| / GRADIENT_REF_N)``."""
        lead = fx.shape[:-2]
        fx = fx.reshape(*lead, -1).astype(np.float64)
        fy = fy.reshape(*lead, -1).astype(np.float64)
        mag = np.hypot(fx, fy)
        k = self.arrow_length * np.minimum(1.0, mag / GRADIENT_REF_N) / np.where(mag > 0, mag, 1.0)
        return np.stack([fx * k, fy * k], axis=-1)

    def surface_vertices(self, q: np.ndarray) -> np.ndarray:
        """Vertices ``(..., n, 3)`` ``(x, y, z)`` of the surfaces of quantised potential images ``q`` (u8,
        ``(..., ny, nx)``; several stacked)."""
        lead = q.shape[:-2]
        z = q[(Ellipsis, *self.surface_rows)].reshape(*lead, -1).astype(np.float32) * np.float32(self.z_per_level)
        out = np.tile(self._flat_surface, (*lead, 1, 1))  # whole (x, y, 0) blocks: quicker than joining columns
        out[..., 2] = z
        return out

    def surface_colours(self, q: np.ndarray) -> np.ndarray:
        """Colours of the surfaces' vertices of quantised images ``q``, all vertices of all images in a row, as
        packed ``0xRRGGBBAA`` (what rerun makes of RGB u8 colours, without converting each one)."""
        return VIRIDIS_RGBA32[q[(Ellipsis, *self.surface_rows)].reshape(-1)]

    def heights_at(self, q: np.ndarray, xy: np.ndarray, which: np.ndarray | None = None) -> np.ndarray:
        """Surface heights of the cells holding the points ``xy`` (``(n, 2)``; outside: the nearest edge cell)
        in the quantised image ``q``, or with ``which`` in the images ``q[which[i]]`` of a stack ``q``."""
        ny, nx = self.shape
        ix = np.clip(((xy[:, 0] - self.x0) / self.cell).astype(np.int64), 0, nx - 1)  # truncation, as int()
        iy = np.clip(((xy[:, 1] - self.y0) / self.cell).astype(np.int64), 0, ny - 1)
        level = q[iy, ix] if which is None else q[which, iy, ix]
        return level.astype(np.float64) * self.z_per_level


def _cell_centres(iy: np.ndarray, ix: np.ndarray, x0: float, y0: float, cell: float) -> np.ndarray:
    """World ``(x, y)`` of the cells ``iy x ix``, row-major ``(len(iy) * len(ix), 2)``."""
    gx, gy = np.meshgrid(x0 + (ix + 0.5) * cell, y0 + (iy + 0.5) * cell)
    return np.column_stack([gx.reshape(-1), gy.reshape(-1)])


def grid_triangles(rows: int, cols: int) -> np.ndarray:
    """Triangle indices (uint32, ``(2*(rows-1)*(cols-1), 3)``) of a row-major vertex grid."""
    i = np.arange(rows * cols, dtype=np.uint32).reshape(rows, cols)
    a, b, c, d = i[:-1, :-1], i[:-1, 1:], i[1:, :-1], i[1:, 1:]
    return np.concatenate([np.stack([a, b, d], -1).reshape(-1, 3), np.stack([a, d, c], -1).reshape(-1, 3)])


def viridis(t: np.ndarray) -> np.ndarray:
    """RGB uint8 colours of ``t`` in [0, 1] (clipped) on the viridis colormap."""
    t = np.clip(np.asarray(t, np.float32), 0.0, 1.0) * (len(_VIRIDIS) - 1)
    k = np.minimum(t.astype(np.int64), len(_VIRIDIS) - 2)
    w = (t - k)[..., None]
    return np.rint(_VIRIDIS[k] * (1 - w) + _VIRIDIS[k + 1] * w).astype(np.uint8)


VIRIDIS_LUT = viridis(np.arange(256) / 255.0)
"""Colour of each quantised potential level (u8 -> RGB)."""
VIRIDIS_RGBA32 = ((VIRIDIS_LUT[:, 0].astype(np.uint32) << 24) | (VIRIDIS_LUT[:, 1].astype(np.uint32) << 16)
                  | (VIRIDIS_LUT[:, 2].astype(np.uint32) << 8) | np.uint32(255))
"""The same colours packed as rerun stores them (``0xRRGGBBAA``, opaque)."""
