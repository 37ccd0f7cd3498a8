"""The navigation potential of ``ebapf_plus``: a windowed, learned navigation function and when to replan it.

Derived sizes (``r`` the robot radius, ``s`` the map cell, ``L`` the sensor range):

* planning cell ``h = max(r, s)``: a passage of width ``2 r + delta`` leaves a band of width
  ``delta - s`` for the robot's centre on the known map, which holds a cell centre once
  ``delta >= h + s`` (a 1 m door for a 0.5 m robot: ``delta = 0.5 m >= 0.35 m``); half that cell
  plans the same paths on the test worlds at four times the cost of a search;
* a cell costs its length, or :data:`~ebapf_sim.planning.BLOCKED_COST` times it where the robot
  does not fit (its centre nearer than ``r + s/2`` to a known cell's centre); a cost that grows as
  the clearance falls (paths down the middle of passages) was measured and dropped: no episode
  more reached, none fewer contacts, paths 2-3 % longer;
* a search that raises the robot's own cost-to-go by more than :data:`DEPRESSION` window
  half-sides found its rim inside a depression of the heuristic (a dead end larger than the
  window) and is redone in a window twice as large, up to :data:`MAX_GROWTH` times: the values it learns
  keep later windows out of the dead end instead of scrubbing it window by window (LRTA*'s
  weakness);
* window half-side ``2 L``: the plan is recentred when the robot is half a window side from its
  centre, and from anywhere in that central zone the sensor sees at most ``L`` farther, so
  everything the robot can see before the next recentre lies inside the window.

Replanning (D*-style trigger): the window is searched again only when there is no plan, when the
robot leaves the central zone, when it is more than two planning cells from the planned path (where
two ways cost nearly the same, the descent of ``D`` may take the other one, whose cells the next
test does not watch), when a newly seen obstacle cell blocks a cell of the planned path (comes
within ``r + s/2`` of its centre: nothing else can make the cheapest path dearer, since known
obstacles only add cost), or when asked (at an equilibrium).
"""

from __future__ import annotations

import math

import numpy as np

from ebapf_sim.grid import OccupancyGrid
from ebapf_sim.planning import (
    BLOCKED_COST,
    Heuristic,
    PlanGrid,
    bilinear,
    clearance_map,
    soften_blocked,
    window_distances,
)

WINDOW_RANGES = 2.0  # window half-side in sensor ranges (see the module docstring)
PLAN_CELL_RADII = 1.0  # planning cell in robot radii (see the module docstring)
DEPRESSION = 0.25  # a search that raises the robot's cost-to-go by this many window half-sides is redone larger
MAX_GROWTH = 8  # ... up to this many times the window's half-side (a search of at most 64 times its cells)


class NavigationFunction:
    """The geodesic distance ``D`` to the goal on the known map, in a window around the robot."""

    def __init__(self, *, bounds: tuple[float, float, float, float], goal: np.ndarray, robot_radius_m: float,
                 map_cell_m: float, sensor_range_m: float, learn: bool = True):
        self.r = float(robot_radius_m)
        self.map_cell = float(map_cell_m)
        self.grid = PlanGrid.over(bounds, max(PLAN_CELL_RADII * self.r, self.map_cell))
        self.goal = (float(goal[0]), float(goal[1]))
        self.heuristic = Heuristic(self.grid, self.goal)
        self.learn = learn
        self.range_m = float(sensor_range_m)
        self.half = 0  # window half-side in planning cells
        self.window: tuple[int, int, int, int] | None = None  # j0, j1, i0, i1
        self.centre: tuple[int, int] = (0, 0)
        self.D: np.ndarray | None = None
        self.path = np.empty((0, 2))
        self._path_reach = (np.empty((0, 2)), np.empty(0))  # path cells, and how near a new obstacle must come
        self.replans = 0

    # -- when to search again ------------------------------------------------------------------
    def stale(self, x: float, y: float, grid: OccupancyGrid, new_cells: int) -> str:
        """Why the plan must be searched again now ('' when it need not)."""
        if self.D is None:
            return "no plan"
        j, i = self.grid.cell(x, y)
        if max(abs(j - self.centre[0]), abs(i - self.centre[1])) > self.half // 2:
            return "left the window's centre"
        path, reach = self._path_reach
        if float(np.min((path[:, 0] - x) ** 2 + (path[:, 1] - y) ** 2)) > (2.0 * self.grid.h) ** 2:
            return "left the planned path"
        if new_cells:
            pts = grid.occupied_centers[grid.n_occupied - new_cells:]
            d2 = (pts[:, None, 0] - path[None, :, 0]) ** 2 + (pts[:, None, 1] - path[None, :, 1]) ** 2
            if bool((d2 < (reach * np.abs(reach))[None, :]).any()):
                return "new obstacles on the path"
        return ""

    # -- the search ----------------------------------------------------------------------------
    def replan(self, x: float, y: float, grid: OccupancyGrid) -> None:
        """Search the window around ``(x, y)``; a search that raises the robot's own cost-to-go by more than
        ``DEPRESSION`` window half-sides (its rim sits in a depression of the heuristic: a dead end larger
        than the window) is repeated in a window twice as large, up to ``MAX_GROWTH`` times the first."""
        g = self.grid
        base = max(2, math.ceil(WINDOW_RANGES * max(self.range_m, 2.0 * self.r) / g.h))
        jc, ic = g.cell(x, y)
        before = float(self.heuristic.values(jc, jc + 1, ic, ic + 1)[0, 0]) if self.learn else 0.0
        half = base
        while True:
            self._search(x, y, grid, half)
            d_here = float(self.D[jc - self.window[0], ic - self.window[2]])
            whole = self.window == (0, g.ny, 0, g.nx)
            if not self.learn or whole or half >= MAX_GROWTH * base or d_here - before <= DEPRESSION * half * g.h:
                break
            half *= 2
        self.half = base
        self.replans += 1

    def _search(self, x: float, y: float, grid: OccupancyGrid, half: int) -> None:
        g = self.grid
        jc, ic = g.cell(x, y)
        # a window that would cross the world's edge is shifted inside it (one shape, one cached graph)
        j0 = min(max(0, jc - half), max(0, g.ny - 2 * half - 1))
        i0 = min(max(0, ic - half), max(0, g.nx - 2 * half - 1))
        j1, i1 = min(g.ny, j0 + 2 * half + 1), min(g.nx, i0 + 2 * half + 1)
        ny, nx = j1 - j0, i1 - i0
        reach = self.r + 0.5 * self.map_cell
        dist = clearance_map(grid.occ, grid.cell_m, g, j0, j1, i0, i1, grid.x0, grid.y0, reach + g.h)
        cost = np.where(dist < reach, BLOCKED_COST, 1.0)
        # sources: the window's rim (where it is not the world's edge) at the heuristic's values
        rim = np.zeros((ny, nx), dtype=bool)
        if j0 > 0:
            rim[0, :] = True
        if j1 < g.ny:
            rim[-1, :] = True
        if i0 > 0:
            rim[:, 0] = True
        if i1 < g.nx:
            rim[:, -1] = True
        h_vals = self.heuristic.values(j0, j1, i0, i1) if self.learn else self.heuristic.euclid(j0, j1, i0, i1)
        src = np.flatnonzero(rim)
        vals = h_vals.ravel()[src]
        gx, gy = self.goal
        u, v = (gx - g.x0) / g.h - 0.5, (gy - g.y0) / g.h - 0.5  # the goal in cell-centre coordinates
        gi, gj = math.floor(u), math.floor(v)
        extra, extra_v = [], []
        for dj in (0, 1):
            for di in (0, 1):
                jj, ii = gj + dj, gi + di
                if j0 <= jj < j1 and i0 <= ii < i1:
                    cx, cy = g.x0 + (ii + 0.5) * g.h, g.y0 + (jj + 0.5) * g.h
                    extra.append((jj - j0) * nx + (ii - i0))
                    extra_v.append(math.hypot(cx - gx, cy - gy))
        if extra:
            src = np.concatenate([src, np.array(extra, dtype=np.int64)])
            vals = np.concatenate([vals, np.array(extra_v)])
        if src.shape[0] == 0:  # the window covers the whole world and the goal is outside it
            src, vals = np.array([(jc - j0) * nx + (ic - i0)]), np.array([math.hypot(x - gx, y - gy)])
        start = (jc - j0) * nx + (ic - i0)
        D, path = window_distances(cost, g.h, src, vals, start)
        if self.learn:
            self.heuristic.learn(j0, i0, D)
        self.D = soften_blocked(D, cost >= BLOCKED_COST, 2.0 * g.h)
        self.window = (j0, j1, i0, i1)
        self.centre = (jc, ic)
        pj, pi = np.divmod(path, nx)
        self.path = np.column_stack([g.x0 + (pi + i0 + 0.5) * g.h, g.y0 + (pj + j0 + 0.5) * g.h])
        # a new obstacle cell changes the cost of a path cell only if it blocks it (comes within r + s/2)
        reach = np.full(pj.shape[0], reach)
        self._path_reach = (self.path, reach)

    # -- reading it ----------------------------------------------------------------------------
    def sample(self, x: float, y: float) -> tuple[float, float, float]:
        """``(D, dD/dx, dD/dy)`` at a point (bilinear between cell centres of the current window)."""
        g = self.grid
        j0, _, i0, _ = self.window
        val, du, dv = bilinear(self.D, (x - g.x0) / g.h - 0.5 - i0, (y - g.y0) / g.h - 0.5 - j0)
        return val, du / g.h, dv / g.h

    def values_at(self, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
        """``D`` at grid points ``(ys[:, None], xs[None, :])``: the window where it covers them, else the heuristic."""
        g = self.grid
        ii = np.clip(((xs - g.x0) / g.h).astype(np.intp), 0, g.nx - 1)
        jj = np.clip(((ys - g.y0) / g.h).astype(np.intp), 0, g.ny - 1)
        out = np.maximum(self.heuristic.learned[np.ix_(jj, ii)],
                         np.hypot(xs[None, :] - self.goal[0], ys[:, None] - self.goal[1]))
        if self.D is not None:
            j0, j1, i0, i1 = self.window
            cols = (xs - g.x0) / g.h - 0.5 - i0
            rows = (ys - g.y0) / g.h - 0.5 - j0
            cin = (cols >= 0) & (cols <= self.D.shape[1] - 1)
            rin = (rows >= 0) & (rows <= self.D.shape[0] - 1)
            if cin.any() and rin.any():
                cu, rv = cols[cin], rows[rin]
                ci = np.minimum(cu.astype(np.intp), max(self.D.shape[1] - 2, 0))
                rj = np.minimum(rv.astype(np.intp), max(self.D.shape[0] - 2, 0))
                fu, fv = cu - ci, rv - rj
                ci1 = np.minimum(ci + 1, self.D.shape[1] - 1)
                rj1 = np.minimum(rj + 1, self.D.shape[0] - 1)
                D = self.D
                a = D[np.ix_(rj, ci)]
                b = D[np.ix_(rj, ci1)]
                c = D[np.ix_(rj1, ci)]
                d = D[np.ix_(rj1, ci1)]
                fu, fv = fu[None, :], fv[:, None]
                block = a * (1 - fu) * (1 - fv) + b * fu * (1 - fv) + c * (1 - fu) * fv + d * fu * fv
                out[np.ix_(np.flatnonzero(rin), np.flatnonzero(cin))] = block
        return out
