"""The robot's occupancy grid: what its range sensor has seen, and nothing else.

Cell ``(iy, ix)`` covers ``x in [x0 + ix*cell, x0 + (ix+1)*cell)``, ``y in [y0 + iy*cell, ...)``;
the array is row-major with ``iy`` (world y) increasing with the row index. A cell is 1 once a
beam has ended in it; unknown cells count as free. A hits-only grid (``forget=False``, static worlds)
only ever adds cells. A forgetting grid (``forget=True``) also clears the known cells that a beam
crossed before its end (less :data:`CARVE_MARGIN_CELLS` cells): what moved away is forgotten, while
static walls stay known because beams keep ending on them (the cells a scan hits are marked after
its beams have carved, so they are always known after :meth:`~OccupancyGrid.integrate`). Marking the
hits and finding the nearest known cell are compiled loops (:mod:`ebapf_sim.jit`).

The straight-line probe of the known map (:meth:`OccupancyGrid.line_clearance`) measures distances
to occupied cell *centres*, the points the potential field's repulsion is computed from.
"""

from __future__ import annotations

import math

import numpy as np

from ebapf_sim.jit import njit
from ebapf_sim.sensors import Scan

CARVE_MARGIN_CELLS = 1.0
"""A beam clears cells only up to this many cells short of its end (the wall it hit keeps its cells)."""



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
        self._fresh = np.empty(256, dtype=np.intp)  # scratch: flat indices of the cells a scan adds
        self._box = np.array([self.ny, -1, self.nx, -1], dtype=np.intp)  # bbox with inclusive ends (empty)
        self.n_occupied = 0
        self.version = 0
        self.bbox: tuple[int, int, int, int] | None = None  # (iy0, iy1, ix0, ix1) of occupied cells, exclusive ends
        self.forget = bool(forget)
        self.removed = 0  # cells cleared by the last integrate()
        # forgetting grid: flat cell -> its row in _pts (-1: free), so that a cleared cell leaves _pts
        self._slot = np.full(self.nx * self.ny, -1, dtype=np.int64) if self.forget else None
        self._cell_of_slot = np.empty(256, dtype=np.int64) if self.forget else None
        self._removed = np.empty(256, dtype=np.int64)  # scratch: flat indices of the cells a scan clears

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
        beams crossed). Returns how many cells are new; :attr:`removed` says how many were cleared.

        The new cells' centres are appended to :attr:`occupied_centers` in ascending flat index
        ``iy * nx + ix`` (one compiled pass over the beams: :func:`_mark_hits`).
        """
        if self.forget:
            self._carve(scan)
        n = scan.points.shape[0]
        if self.n_occupied + n > self._pts.shape[0]:
            self._grow(self.n_occupied + n)
        if n > self._fresh.shape[0]:
            self._fresh = np.empty(n, dtype=np.intp)
        added = _mark_hits(self._flat, scan.points, scan.hit, self.x0, self.y0, 1.0 / self.cell_m, self.cell_m,
                           self.nx, self.ny, self._fresh, self._pts, self.n_occupied, self._box)
        if added == 0:
            return 0
        if self._slot is not None:
            self._track(self._fresh[:added])
        self.n_occupied += added
        b = self._box
        self.bbox = (int(b[0]), int(b[1]) + 1, int(b[2]), int(b[3]) + 1)
        self.version += 1
        return added

    def _carve(self, scan: Scan) -> None:
        """Clear the known cells each beam enters short of its end (an exact grid traversal, compiled:
        :func:`_carve_cells`), swap-removing them from ``_pts``."""
        self.removed = 0
        if self.n_occupied == 0:
            return
        if self._removed.shape[0] < self.n_occupied:
            self._removed = np.empty(max(2 * self._removed.shape[0], self.n_occupied), dtype=np.int64)
        self.n_occupied, k = _carve_cells(self._flat, self.nx, self.ny, self.x0, self.y0, self.cell_m,
                                          float(scan.origin[0]), float(scan.origin[1]), scan.angles, scan.ranges,
                                          CARVE_MARGIN_CELLS * self.cell_m, self._slot,
                                          self._cell_of_slot, self._pts, self.n_occupied, self._removed)
        self.removed = int(k)
        if k:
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

    def _grow(self, need: int) -> None:
        grown = np.empty((max(2 * self._pts.shape[0], need), 2))
        grown[: self.n_occupied] = self._pts[: self.n_occupied]
        self._pts = grown

    def _window_bounds(self, x: float, y: float, radius_m: float) -> tuple[int, int, int, int]:
        """``(iy0, iy1, ix0, ix1)``: the cells (exclusive ends) whose centre may lie within ``radius_m``."""
        inv = 1.0 / self.cell_m
        r = radius_m * inv
        ix0 = max(int(math.floor((x - self.x0) * inv - r)), 0)
        ix1 = min(int(math.floor((x - self.x0) * inv + r)) + 1, self.nx)
        iy0 = max(int(math.floor((y - self.y0) * inv - r)), 0)
        iy1 = min(int(math.floor((y - self.y0) * inv + r)) + 1, self.ny)
        return iy0, iy1, ix0, ix1

    def window(self, x: float, y: float, radius_m: float) -> np.ndarray:
        """Centres of occupied cells whose centre may lie within ``radius_m`` of ``(x, y)``."""
        iy0, iy1, ix0, ix1 = self._window_bounds(x, y, radius_m)
        if ix0 >= ix1 or iy0 >= iy1:
            return np.empty((0, 2))
        sub = self.occ[iy0:iy1, ix0:ix1]
        jj, ii = np.nonzero(sub)
        if jj.shape[0] == 0:
            return np.empty((0, 2))
        return np.column_stack([self.x0 + (ii + ix0 + 0.5) * self.cell_m, self.y0 + (jj + iy0 + 0.5) * self.cell_m])

    def nearest(self, x: float, y: float, radius_m: float) -> tuple[float, float, float] | None:
        """``(squared distance, cx, cy)`` of the nearest occupied cell centre among :meth:`window`'s, or ``None``.

        The first of equally near cells in row-major order, as ``argmin`` over :meth:`window` picks it;
        read from :attr:`occ` every call (one compiled pass over the window), so it holds whatever
        the map holds now.
        """
        d2, cx, cy = _nearest_in(self.occ, x, y, radius_m, self.x0, self.y0, self.cell_m)
        if d2 == math.inf:
            return None
        return d2, cx, cy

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


# -- compiled kernels ---------------------------------------------------------------------------------
@njit
def _mark_hits(flat: np.ndarray, points: np.ndarray, hit: np.ndarray, x0: float, y0: float, inv: float, cell: float,
               nx: int, ny: int, fresh: np.ndarray, pts: np.ndarray, n_pts: int,
               box: np.ndarray) -> int:  # pragma: no cover - compiled
    """Mark the cells of the hit points in ``flat``; append their centres to ``pts`` from ``n_pts`` on.

    ``fresh`` is scratch space of at least ``len(points)``; on return ``fresh[:added]`` holds the new
    cells' flat indices, ascending.

    A cell is ``int((p - origin) * inv)`` per axis (truncated, then clipped to the grid); the new cells'
    centres ``origin + (i + 0.5) * cell`` are appended in ascending flat index, each once, and the
    inclusive bounding box ``box = [iy0, iy1, ix0, ix1]`` grows to hold them. Returns how many are new.
    """
    m = 0
    for k in range(points.shape[0]):
        if not hit[k]:
            continue
        ix = min(max(int((points[k, 0] - x0) * inv), 0), nx - 1)
        iy = min(max(int((points[k, 1] - y0) * inv), 0), ny - 1)
        f = iy * nx + ix
        if not flat[f]:
            fresh[m] = f
            m += 1
    if m == 0:
        return 0
    for j in range(1, m):  # insertion sort: a few cells a step
        f = fresh[j]
        i = j - 1
        while i >= 0 and fresh[i] > f:
            fresh[i + 1] = fresh[i]
            i -= 1
        fresh[i + 1] = f
    added = 0
    for j in range(m):
        f = fresh[j]
        if flat[f]:
            continue  # a duplicate of the previous one
        flat[f] = True
        fresh[added] = f  # fresh[:added] ends up holding the new cells, ascending
        iy = f // nx
        ix = f - iy * nx
        pts[n_pts + added, 0] = x0 + (ix + 0.5) * cell
        pts[n_pts + added, 1] = y0 + (iy + 0.5) * cell
        added += 1
        box[0] = min(box[0], iy)
        box[1] = max(box[1], iy)
        box[2] = min(box[2], ix)
        box[3] = max(box[3], ix)
    return added


@njit
def _nearest_in(occ: np.ndarray, x: float, y: float, radius_m: float, x0: float, y0: float,
                cell: float) -> tuple[float, float, float]:  # pragma: no cover - compiled
    """Squared distance and centre of the nearest occupied cell of the window of ``radius_m`` around ``(x, y)``
    (the cells of :meth:`OccupancyGrid._window_bounds`, the same arithmetic); ``inf`` if there is none."""
    ny, nx = occ.shape
    inv = 1.0 / cell
    r = radius_m * inv
    ix0 = max(int(math.floor((x - x0) * inv - r)), 0)
    ix1 = min(int(math.floor((x - x0) * inv + r)) + 1, nx)
    iy0 = max(int(math.floor((y - y0) * inv - r)), 0)
    iy1 = min(int(math.floor((y - y0) * inv + r)) + 1, ny)
    best = math.inf
    bx = by = math.nan
    for jj in range(iy0, iy1):
        cy = y0 + (jj + 0.5) * cell
        for ii in range(ix0, ix1):
            if occ[jj, ii]:
                cx = x0 + (ii + 0.5) * cell
                d2 = (cx - x) ** 2 + (cy - y) ** 2
                if d2 < best:
                    best = d2
                    bx = cx
                    by = cy
    return best, bx, by


@njit
def _carve_cells(flat: np.ndarray, nx: int, ny: int, x0: float, y0: float, cell: float, ox: float, oy: float,
                 angles: np.ndarray, ranges: np.ndarray, margin: float, slot: np.ndarray, cell_of: np.ndarray,
                 pts: np.ndarray, n_occupied: int, removed: np.ndarray) -> tuple[int, int]:
    """Clear every known cell a beam ``(ox, oy) + t * (cos, sin)(angles[b])`` enters at
    ``t < ranges[b] - margin`` (the exact cell
    sequence of the segment: Amanatides & Woo's traversal), swap-removing each from ``pts``/``cell_of``
    (the last row moves into the freed one) and writing its flat index to ``removed``.

    Returns ``(n_occupied, cleared)``.
    """
    inv = 1.0 / cell
    gx = (ox - x0) * inv
    gy = (oy - y0) * inv
    cleared = 0
    for b in range(angles.shape[0]):
        length = (ranges[b] - margin) * inv  # in cells
        if not length > 0.0:
            continue
        dx = math.cos(angles[b])
        dy = math.sin(angles[b])
        ix = int(math.floor(gx))
        iy = int(math.floor(gy))
        sx = 1 if dx > 0.0 else -1
        sy = 1 if dy > 0.0 else -1
        tx = ((ix + (1 if dx > 0.0 else 0)) - gx) / dx if dx != 0.0 else math.inf  # t of the next x line
        ty = ((iy + (1 if dy > 0.0 else 0)) - gy) / dy if dy != 0.0 else math.inf
        ddx = abs(1.0 / dx) if dx != 0.0 else math.inf
        ddy = abs(1.0 / dy) if dy != 0.0 else math.inf
        t = 0.0
        while t < length and 0 <= ix < nx and 0 <= iy < ny:  # a beam that leaves the grid never comes back
            c = iy * nx + ix
            if flat[c]:
                flat[c] = False
                row = slot[c]
                last = n_occupied - 1
                if row != last:
                    moved = cell_of[last]
                    pts[row, 0] = pts[last, 0]
                    pts[row, 1] = pts[last, 1]
                    cell_of[row] = moved
                    slot[moved] = row
                slot[c] = -1
                n_occupied = last
                removed[cleared] = c
                cleared += 1
            if tx < ty:
                t = tx
                tx += ddx
                ix += sx
            else:
                t = ty
                ty += ddy
                iy += sy
    return n_occupied, cleared
