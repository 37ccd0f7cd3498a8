"""A navigation function on a partly known map: geodesic distance to the goal, in a window.

Pure numpy/scipy. The robot's known obstacles live in its occupancy grid; everything else counts as
free (the free-space assumption of D*-style planners). The navigation function ``D`` is the cost
of the cheapest 8-connected path to the goal on a *planning grid* of square cells of side ``h``
over the world bounds, where a cell costs its length, or :data:`BLOCKED_COST` times it where the
robot does not fit (finite, so ``D`` stays defined and a passage that the grid's quantisation closed
can still be tried when there is no other way).

``D`` is computed only in a square window around the robot (its cost does not depend on the
world's size): Dijkstra from the goal (if inside) and from every cell of the window's rim, each
starting at its value in a :class:`Heuristic`: the straight-line distance to the goal, or more
where an earlier window learned it (LSS-LRTA*'s update: after each search every window cell's
value is raised to what the search found). Known obstacles only ever add cost, so both stay lower
bounds of the true cost-to-go and the learned values never need to fall: a dead end is not
entered twice.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

BLOCKED_COST = 1.0e4
"""Cost per metre of a cell the robot does not fit in (a path crosses one only if every other way
is about ``BLOCKED_COST`` times longer)."""

_EPS = 1e-6  # added to source edges (csgraph drops zero-weight entries); subtracted from the result
_STEPS = ((0, 1, 1.0), (1, 0, 1.0), (1, 1, math.sqrt(2.0)), (1, -1, math.sqrt(2.0)))


@dataclass(frozen=True, slots=True)
class PlanGrid:
    """Geometry of a planning grid: cell ``(j, i)`` has its centre at ``(x0 + (i+.5) h, y0 + (j+.5) h)``."""

    x0: float
    y0: float
    h: float
    nx: int
    ny: int

    @classmethod
    def over(cls, bounds: tuple[float, float, float, float], h: float) -> PlanGrid:
        nx = max(1, math.ceil((bounds[2] - bounds[0]) / h - 1e-9))
        ny = max(1, math.ceil((bounds[3] - bounds[1]) / h - 1e-9))
        return cls(float(bounds[0]), float(bounds[1]), float(h), nx, ny)

    def cell(self, x: float, y: float) -> tuple[int, int]:
        """``(j, i)`` of the cell holding a point, clipped to the grid."""
        i = min(self.nx - 1, max(0, int((x - self.x0) / self.h)))
        j = min(self.ny - 1, max(0, int((y - self.y0) / self.h)))
        return j, i

    def centres(self, j0: int, j1: int, i0: int, i1: int) -> tuple[np.ndarray, np.ndarray]:
        """Centre coordinates (x of columns ``i0:i1``, y of rows ``j0:j1``)."""
        return (self.x0 + (np.arange(i0, i1) + 0.5) * self.h, self.y0 + (np.arange(j0, j1) + 0.5) * self.h)


class Heuristic:
    """Lower bounds of the cost-to-go: ``max(learned, straight-line distance to the goal)`` per planning cell.

    ``learned`` starts at 0 everywhere (an untouched page of a zeroed array costs no memory).
    """

    def __init__(self, grid: PlanGrid, goal: tuple[float, float]):
        self.grid = grid
        self.goal = (float(goal[0]), float(goal[1]))
        self.learned = np.zeros((grid.ny, grid.nx), dtype=np.float32)

    def euclid(self, j0: int, j1: int, i0: int, i1: int) -> np.ndarray:
        xs, ys = self.grid.centres(j0, j1, i0, i1)
        return np.hypot(xs[None, :] - self.goal[0], ys[:, None] - self.goal[1])

    def values(self, j0: int, j1: int, i0: int, i1: int) -> np.ndarray:
        return np.maximum(self.learned[j0:j1, i0:i1], self.euclid(j0, j1, i0, i1))

    def learn(self, j0: int, i0: int, d: np.ndarray) -> None:
        """Raise the stored values of a block of cells to ``d`` (LSS-LRTA*'s update)."""
        blk = self.learned[j0:j0 + d.shape[0], i0:i0 + d.shape[1]]
        np.maximum(blk, d.astype(np.float32), out=blk)


@lru_cache(maxsize=8)
def _structure(ny: int, nx: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """CSR layout of the 8-connected grid graph of a ``ny x nx`` block, built once per shape.

    Returns ``(indptr, indices, a, b, length)``: CSR slot ``k`` is the edge ``a[k] -> b[k]`` of length
    ``length[k]`` cells (1 or sqrt 2).
    """
    idx = np.arange(ny * nx).reshape(ny, nx)
    a_parts, b_parts, l_parts = [], [], []
    for dy, dx, length in _STEPS:
        a = idx[0:ny - dy, max(0, -dx):nx - max(0, dx)].ravel()
        b = idx[dy:ny, max(0, dx):nx + min(0, dx)].ravel()
        a_parts += [a, b]
        b_parts += [b, a]
        l_parts.append(np.full(2 * a.size, length))
    a = np.concatenate(a_parts)
    b = np.concatenate(b_parts)
    length = np.concatenate(l_parts)
    order = np.lexsort((b, a))
    a, b, length = a[order], b[order], length[order]
    indptr = np.zeros(ny * nx + 1, dtype=np.int64)
    np.cumsum(np.bincount(a, minlength=ny * nx), out=indptr[1:])
    return indptr, b.astype(np.int32), a, b, length


def window_distances(cost: np.ndarray, h: float, sources: np.ndarray, source_values: np.ndarray,
                     start: int) -> tuple[np.ndarray, np.ndarray]:
    """Dijkstra on an 8-connected block of cells from several sources with initial values.

    Args:
        cost: ``(ny, nx)`` cost per metre of each cell; an edge costs the mean of its two cells
            times its length.
        h: cell side (m).
        sources: flat indices of the source cells; ``source_values`` their initial values.
        start: flat index of the cell whose cheapest path is returned.

    Returns:
        ``(D, path)``: the distances ``(ny, nx)`` and the flat indices of the cells on the cheapest
        path from ``start`` to a source (``start`` first).
    """
    ny, nx = cost.shape
    n = ny * nx
    indptr, indices, a, b, length = _structure(ny, nx)
    flat = cost.ravel()
    data = 0.5 * (flat[a] + flat[b]) * length * h
    k = sources.shape[0]
    from scipy.sparse import csr_matrix  # imported on first use: a run of another controller never pays for it
    from scipy.sparse.csgraph import dijkstra

    graph = csr_matrix((np.concatenate([data, source_values + _EPS]),
                        np.concatenate([indices, sources.astype(np.int32)]),
                        np.concatenate([indptr, [indptr[-1] + k]])), shape=(n + 1, n + 1))
    dist, pred = dijkstra(graph, directed=True, indices=n, return_predecessors=True)
    path = [start]
    node = start
    while True:
        node = int(pred[node])
        if node < 0 or node == n:
            break
        path.append(node)
    return (dist[:n] - _EPS).reshape(ny, nx), np.array(path, dtype=np.int64)


def clearance_map(occ: np.ndarray, map_cell: float, plan: PlanGrid, j0: int, j1: int, i0: int, i1: int,
                  map_x0: float, map_y0: float, reach_m: float) -> np.ndarray:
    """Distance (m, capped near ``reach_m``) from each planning-cell centre of a block to the nearest known cell centre.

    The distance transform runs on the map cells under the block plus ``reach_m`` around it, so
    obstacles just outside the block count.
    """
    xs, ys = plan.centres(j0, j1, i0, i1)
    mx0 = max(0, int((xs[0] - reach_m - map_x0) / map_cell))
    mx1 = min(occ.shape[1], int((xs[-1] + reach_m - map_x0) / map_cell) + 2)
    my0 = max(0, int((ys[0] - reach_m - map_y0) / map_cell))
    my1 = min(occ.shape[0], int((ys[-1] + reach_m - map_y0) / map_cell) + 2)
    sub = occ[my0:my1, mx0:mx1]
    if not sub.any():
        return np.full((j1 - j0, i1 - i0), math.inf)
    from scipy import ndimage

    dist, (iy, ix) = ndimage.distance_transform_edt(~sub, return_indices=True)
    ci = np.clip(((xs - map_x0) / map_cell).astype(np.intp) - mx0, 0, sub.shape[1] - 1)
    cj = np.clip(((ys - map_y0) / map_cell).astype(np.intp) - my0, 0, sub.shape[0] - 1)
    near_j = iy[np.ix_(cj, ci)]
    near_i = ix[np.ix_(cj, ci)]
    ox = map_x0 + (near_i + mx0 + 0.5) * map_cell - xs[None, :]
    oy = map_y0 + (near_j + my0 + 0.5) * map_cell - ys[:, None]
    return np.hypot(ox, oy)


def bilinear(values: np.ndarray, u: float, v: float) -> tuple[float, float, float]:
    """Bilinear interpolation of ``values[row, col]`` at fractional ``(col=u, row=v)`` with its gradient.

    Returns ``(value, d/du, d/dv)``; points outside the block are clamped to its edge.
    """
    ny, nx = values.shape
    u = min(max(u, 0.0), nx - 1.0)
    v = min(max(v, 0.0), ny - 1.0)
    i = min(int(u), nx - 2) if nx > 1 else 0
    j = min(int(v), ny - 2) if ny > 1 else 0
    fu, fv = u - i, v - j
    i1, j1 = min(i + 1, nx - 1), min(j + 1, ny - 1)
    a, b = float(values[j, i]), float(values[j, i1])
    c, d = float(values[j1, i]), float(values[j1, i1])
    val = a * (1 - fu) * (1 - fv) + b * fu * (1 - fv) + c * (1 - fu) * fv + d * fu * fv
    du = (b - a) * (1 - fv) + (d - c) * fv
    dv = (c - a) * (1 - fu) + (d - b) * fu
    return val, du, dv


def soften_blocked(d: np.ndarray, blocked: np.ndarray, step: float) -> np.ndarray:
    """``d`` with each blocked cell next to a free one set to the least free neighbour's value plus ``step`` times
    the step length in cells (the potential the robot feels at a wall rises like a steep clearance cost, not
    like :data:`BLOCKED_COST`, so the force between a wall and a passage stays along the passage)."""
    if not blocked.any():
        return d
    ny, nx = d.shape
    free = np.where(blocked, np.inf, d)
    best = np.full_like(d, np.inf)
    pad = np.pad(free, 1, constant_values=np.inf)
    for dy, dx, length in ((0, 1, 1.0), (1, 0, 1.0), (1, 1, math.sqrt(2.0)), (1, -1, math.sqrt(2.0))):
        for sy, sx in ((dy, dx), (-dy, -dx)):
            np.minimum(best, pad[1 + sy:1 + sy + ny, 1 + sx:1 + sx + nx] + step * length, out=best)
    out = d.copy()
    soft = blocked & np.isfinite(best)
    out[soft] = np.minimum(d[soft], best[soft])
    return out
