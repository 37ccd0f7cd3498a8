"""The robot's occupancy grid: what its range sensor has seen, and nothing else.

Cell ``(iy, ix)`` covers ``x in [x0 + ix*cell, x0 + (ix+1)*cell)``, ``y in [y0 + iy*cell, ...)``;
the array is row-major with ``iy`` (world y) increasing with the row index. A cell is 1 once a
beam has ended in it; unknown cells count as free. A hits-only grid (``forget=False``, static worlds)
only ever adds cells. A forgetting grid (``forget=True``) also clears the known cells that a beam
crossed before its end (less :data:`CARVE_MARGIN_CELLS` cells): what moved away is forgotten, while
static walls stay known because beams keep ending on them (the cells a scan hits are marked after
its beams have carved, so they are always known after :meth:`~OccupancyGrid.integrate`).

The straight-line probe of the known map (:meth:`OccupancyGrid.line_clearance`) measures distances
to occupied cell *centres*, the points the potential field's repulsion is computed from.
"""

from __future__ import annotations

import math

import numpy as np

from ebapf_sim.sensors import Scan

CARVE_MARGIN_CELLS = 1.0
"""A beam clears cells only up to this many cells short of its end (the wall it hit keeps its cells)."""

CARVE_STEP_CELLS = 0.25
"""Beams are sampled every this many cells when carving (a cell clipped by less is kept)."""


class OccupancyGrid:
    """Occupancy grid over the world bounds: hits-only, or forgetting what beams see through."""

    def __init__(self, bounds: tuple[float, float, float, float], cell_m: float, *, forget: bool = False):
        if not cell_m > 0.0:
            raise ValueError("cell must be > 0")
        self.x0, self.y0 = float(bounds[0]), float(bounds[1])
        self.cell_m = float(cell_m)
        self.nx = max(1, math.ceil((bounds[2] - bounds[0]) / cell_m - 1e-9))
        self.ny = max(1, math.ceil((bounds[3] - bounds[1]) / cell_m - 1e-9))
        self.occ = np.zeros((self.ny, self.nx), dtype=bool)
        self._flat = self.occ.reshape(-1)  # a view: flat cell index iy * nx + ix
        self._origin = np.array([self.x0, self.y0])
        self._max_ij = np.array([self.nx - 1, self.ny - 1])
        self._pts = np.empty((256, 2))
        self.n_occupied = 0
        self.version = 0
        self.bbox: tuple[int, int, int, int] | None = None  # (iy0, iy1, ix0, ix1) of occupied cells, exclusive ends
        self.forget = bool(forget)
        self.removed = 0  # cells cleared by the last integrate()
        self.removed_centers = np.empty((0, 2))
        # forgetting grid: flat cell -> its row in _pts (-1: free), so that a cleared cell leaves _pts
        self._slot = np.full(self.nx * self.ny, -1, dtype=np.int64) if self.forget else None
        self._cell_of_slot = np.empty(256, dtype=np.int64) if self.forget else None

    @property
    def shape(self) -> tuple[int, int]:
        return self.ny, self.nx

    @property
    def occupied_centers(self) -> np.ndarray:
        """World coordinates of every occupied cell centre: in order of discovery for a hits-only grid;
        for a forgetting grid the cells added by the last :meth:`integrate` are still the last ones."""
        return self._pts[: self.n_occupied]

    def cell_of(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(ix, iy)`` of the cells holding ``points`` (N, 2), clipped to the grid."""
        inv = 1.0 / self.cell_m
        ix = np.clip(((points[:, 0] - self.x0) * inv).astype(np.intp), 0, self.nx - 1)
        iy = np.clip(((points[:, 1] - self.y0) * inv).astype(np.intp), 0, self.ny - 1)
        return ix, iy

    def center(self, ix: np.ndarray | int, iy: np.ndarray | int) -> np.ndarray:
        """World coordinates of cell centres."""
        return np.stack([self.x0 + (np.asarray(ix) + 0.5) * self.cell_m,
                         self.y0 + (np.asarray(iy) + 0.5) * self.cell_m], axis=-1)

    def integrate(self, scan: Scan) -> int:
        """Mark the cells where beams ended on an obstacle (a forgetting grid first clears the cells the
        beams crossed). Returns how many cells are new; :attr:`removed` says how many were cleared."""
        if self.forget:
            self._carve(scan)
        pts = scan.points[scan.hit]
        if pts.shape[0] == 0:
            return 0
        ij = ((pts - self._origin) * (1.0 / self.cell_m)).astype(np.intp)
        np.clip(ij, 0, self._max_ij, out=ij)
        flat = ij[:, 1] * self.nx + ij[:, 0]
        fresh = ~self._flat[flat]
        if not fresh.any():
            return 0
        flat = np.unique(flat[fresh])
        self._flat[flat] = True
        iy, ix = np.divmod(flat, self.nx)
        if self._slot is not None:
            self._track(flat)
        self._append(self.center(ix, iy))
        lo_y, hi_y, lo_x, hi_x = int(iy.min()), int(iy.max()) + 1, int(ix.min()), int(ix.max()) + 1
        if self.bbox is not None:
            lo_y, hi_y = min(lo_y, self.bbox[0]), max(hi_y, self.bbox[1])
            lo_x, hi_x = min(lo_x, self.bbox[2]), max(hi_x, self.bbox[3])
        self.bbox = (lo_y, hi_y, lo_x, hi_x)
        self.version += 1
        return int(flat.shape[0])

    def _carve(self, scan: Scan) -> None:
        """Clear the known cells each beam crossed short of its end (swap-removing them from ``_pts``)."""
        self.removed = 0
        if self.n_occupied == 0:
            self.removed_centers = np.empty((0, 2))
            return
        reach = scan.ranges - CARVE_MARGIN_CELLS * self.cell_m
        step = CARVE_STEP_CELLS * self.cell_m
        n = int(max(0.0, float(reach.max())) // step) + 1
        s = np.arange(n) * step
        keep = s[None, :] <= reach[:, None]
        if not keep.any():
            self.removed_centers = np.empty((0, 2))
            return
        dirs = scan.points - scan.origin
        with np.errstate(invalid="ignore", divide="ignore"):
            unit = dirs / np.maximum(scan.ranges, 1e-12)[:, None]
        inv = 1.0 / self.cell_m
        ox, oy = (scan.origin[0] - self.x0) * inv, (scan.origin[1] - self.y0) * inv
        ix = (ox + unit[:, :1] * (s * inv))[keep].astype(np.intp)
        iy = (oy + unit[:, 1:] * (s * inv))[keep].astype(np.intp)
        inside = (ix >= 0) & (ix < self.nx) & (iy >= 0) & (iy < self.ny)
        flat = iy[inside] * self.nx + ix[inside]
        flat = flat[self._flat[flat]]
        if flat.shape[0] == 0:
            self.removed_centers = np.empty((0, 2))
            return
        flat = np.unique(flat)
        self._flat[flat] = False
        riy, rix = np.divmod(flat, self.nx)
        self.removed_centers = self.center(rix, riy)
        slot, cell_of = self._slot, self._cell_of_slot
        for cell in flat.tolist():  # swap-remove: the last row moves into the freed one
            row = int(slot[cell])
            last = self.n_occupied - 1
            if row != last:
                moved = int(cell_of[last])
                self._pts[row] = self._pts[last]
                cell_of[row] = moved
                slot[moved] = row
            slot[cell] = -1
            self.n_occupied = last
        self.removed = int(flat.shape[0])
        self.version += 1

    def _track(self, flat: np.ndarray) -> None:
        """Record the rows the new cells ``flat`` will take in ``_pts``."""
        n0, n = self.n_occupied, flat.shape[0]
        if n0 + n > self._cell_of_slot.shape[0]:
            grown = np.empty(max(2 * self._cell_of_slot.shape[0], n0 + n), dtype=np.int64)
            grown[:n0] = self._cell_of_slot[:n0]
            self._cell_of_slot = grown
        self._cell_of_slot[n0:n0 + n] = flat
        self._slot[flat] = np.arange(n0, n0 + n)

    def mark_points(self, points: np.ndarray) -> int:
        """Mark arbitrary world points as occupied (tests and tools)."""
        pts = np.asarray(points, dtype=float).reshape(-1, 2)
        n = pts.shape[0]
        fake = Scan(origin=np.zeros(2), angles=np.zeros(n), ranges=np.zeros(n), hit=np.ones(n, bool), points=pts)
        return self.integrate(fake)

    def _append(self, centers: np.ndarray) -> None:
        n = centers.shape[0]
        if self.n_occupied + n > self._pts.shape[0]:
            grown = np.empty((max(2 * self._pts.shape[0], self.n_occupied + n), 2))
            grown[: self.n_occupied] = self._pts[: self.n_occupied]
            self._pts = grown
        self._pts[self.n_occupied: self.n_occupied + n] = centers
        self.n_occupied += n

    def window(self, x: float, y: float, radius_m: float) -> np.ndarray:
        """Centres of occupied cells whose centre may lie within ``radius_m`` of ``(x, y)``."""
        inv = 1.0 / self.cell_m
        r = radius_m * inv
        ix0 = max(int(math.floor((x - self.x0) * inv - r)), 0)
        ix1 = min(int(math.floor((x - self.x0) * inv + r)) + 1, self.nx)
        iy0 = max(int(math.floor((y - self.y0) * inv - r)), 0)
        iy1 = min(int(math.floor((y - self.y0) * inv + r)) + 1, self.ny)
        if ix0 >= ix1 or iy0 >= iy1:
            return np.empty((0, 2))
        sub = self.occ[iy0:iy1, ix0:ix1]
        jj, ii = np.nonzero(sub)
        if jj.shape[0] == 0:
            return np.empty((0, 2))
        return np.column_stack([self.x0 + (ii + ix0 + 0.5) * self.cell_m, self.y0 + (jj + iy0 + 0.5) * self.cell_m])

    def line_clearance(self, start: np.ndarray | tuple[float, float], end: np.ndarray | tuple[float, float],
                       cap_m: float) -> float:
        """Distance from the segment ``start -> end`` to the nearest known cell centre, at most ``cap_m``."""
        ax, ay = float(start[0]), float(start[1])
        dx, dy = float(end[0]) - ax, float(end[1]) - ay
        L = math.hypot(dx, dy)
        cand = self.window(ax + 0.5 * dx, ay + 0.5 * dy, 0.5 * L + float(cap_m) + self.cell_m)
        if cand.shape[0] == 0:
            return float(cap_m)
        rx, ry = cand[:, 0] - ax, cand[:, 1] - ay
        t = np.clip((rx * dx + ry * dy) / (L * L), 0.0, 1.0) if L > 0.0 else np.zeros(rx.shape[0])
        return min(float(cap_m), float(np.sqrt(np.min((rx - t * dx) ** 2 + (ry - t * dy) ** 2))))
