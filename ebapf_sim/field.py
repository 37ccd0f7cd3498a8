"""The artificial potential field: pure numpy (and compiled kernels for the display image), no physics.

Potentials (``d`` = distance to the goal, ``rho`` = clearance = distance to the nearest known
obstacle cell centre minus the robot radius):

* attractive: ``U_att = 0.5*ka*d**2`` for ``d <= d_max_m``, then a cone
  ``0.5*ka*d_max_m**2 + q_n*(d - d_max_m)`` (the paper's D and Q): the pull is ``ka*d``, capped at ``q_n``.
* repulsive (Khatib): ``U_rep = 0.5*kr*(1/rho - 1/rho0_m)**2`` for ``rho_min_m <= rho <= rho0_m``, 0 beyond
  ``rho0_m``. Below ``rho_min_m`` the potential continues along its tangent, so it stays finite at contact
  (and inside an obstacle) while its gradient keeps its largest value, pointing out of the obstacle.
* virtual sources: the same Khatib law around a point, with their own gain and range; the tangent
  continuation starts where the source's force reaches ``source_fmax_n``, which caps each source's push
  while keeping it an exact gradient.

The force used by the controller is ``-grad U`` of exactly these functions, evaluated at the robot's
position (continuous, not floored to a cell); :meth:`PotentialField.image` samples the same functions
at cell centres for display. Per-step cost: the nearest known obstacle is searched in a window of
radius ``rho0_m + radius`` around the robot, so it does not depend on the grid's size.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache
from typing import NamedTuple

import numpy as np

from ebapf_sim.grid import OccupancyGrid
from ebapf_sim.jit import njit
from ebapf_sim.types import FieldImage, VirtualSource
from ebapf_sim.validate import require_positive

IMAGE_SIDE = 128  # display images are subsampled to at most about this many pixels a side


@dataclass(frozen=True, slots=True, kw_only=True)
class FieldParams:
    """Gains and ranges of the potential field (SI units).

    Attributes:
        ka: attractive gain (N/m).
        q_n: cap on the attractive force beyond ``d_max_m`` (N); the paper's Q.
        d_max_m: distance to the goal beyond which the pull is ``q_n`` (m); the paper's D.
        kr: Khatib repulsive gain (N·m).
        rho0_m: obstacle influence range, as clearance (m).
        rho_min_m: clearance below which the repulsive potential continues linearly (m).
    """

    ka: float = 1.0
    q_n: float = 2.0
    d_max_m: float = 2.0
    kr: float = 0.5
    rho0_m: float = 1.0
    rho_min_m: float = 0.02

    def __post_init__(self) -> None:
        require_positive(self, ("ka", "q_n", "d_max_m", "kr", "rho0_m", "rho_min_m"))
        if self.rho_min_m >= self.rho0_m:
            raise ValueError("rho_min_m: must be < rho0_m")


def capped_quadratic(e: float, k: float, e_cap: float, slope: float) -> tuple[float, float]:
    """``U = 0.5*k*e**2`` up to ``e_cap``, then the line ``0.5*k*e_cap**2 + slope*(e - e_cap)``.

    Returns ``(U, dU/de)``: the pull is ``k*e``, and ``slope`` beyond the cap (the attraction's
    cone; ``slope = k*e_cap`` makes the gradient continuous).
    """
    if e <= e_cap:
        return 0.5 * k * e * e, k * e
    return 0.5 * k * e_cap * e_cap + slope * (e - e_cap), slope


def capped_quadratic_array(e: np.ndarray, k: float, e_cap: float, slope: float) -> tuple[np.ndarray, np.ndarray]:
    """Vectorised :func:`capped_quadratic` (the same values, element by element)."""
    near = e <= e_cap
    return (np.where(near, 0.5 * k * e * e, 0.5 * k * e_cap * e_cap + slope * (e - e_cap)),
            np.where(near, k * e, slope))


def khatib(rho: float, k: float, rho0: float, rho_c: float) -> tuple[float, float]:
    """Khatib potential and its derivative ``dU/drho`` at clearance ``rho``.

    Linear (tangent) continuation below ``rho_c``; zero beyond ``rho0``.
    """
    if rho >= rho0:
        return 0.0, 0.0
    if rho >= rho_c:
        a = 1.0 / rho - 1.0 / rho0
        return 0.5 * k * a * a, -k * a / (rho * rho)
    a = 1.0 / rho_c - 1.0 / rho0
    slope = -k * a / (rho_c * rho_c)
    return 0.5 * k * a * a + slope * (rho - rho_c), slope


@lru_cache(maxsize=64)
def saturation_clearance(k: float, rho0: float, fmax: float, rho_min: float) -> float:
    """Clearance at which the Khatib force ``k*(1/rho - 1/rho0)/rho**2`` equals ``fmax``."""
    def force(r: float) -> float:
        return k * (1.0 / r - 1.0 / rho0) / (r * r)

    if force(rho_min) <= fmax:
        return rho_min
    lo, hi = rho_min, rho0
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        if force(mid) > fmax:
            lo = mid
        else:
            hi = mid
    return hi


@dataclass(slots=True)  # built every step: not frozen (3x cheaper to build); treat as read-only
class FieldSample:
    """The field at one point: potentials, forces (``-grad``) and the nearest known obstacle."""

    u_att: float
    u_rep: float
    u_src: float
    f_att: np.ndarray
    f_rep: np.ndarray
    f_src: np.ndarray
    clearance_m: float
    nearest: np.ndarray | None
    # f_total, once computed (not an argument: dataclasses.replace() of a component must not keep a stale sum)
    _total: np.ndarray | None = field(default=None, init=False, repr=False, compare=False)

    @property
    def u(self) -> float:
        return self.u_att + self.u_rep + self.u_src

    @property
    def f_total(self) -> np.ndarray:
        """``f_att + f_rep + f_src``."""
        if self._total is None:
            self._total = self.f_att + self.f_rep + self.f_src
        return self._total


class PotentialField:
    """Evaluates the total potential of a known grid, a goal and virtual sources."""

    def __init__(self, params: FieldParams, *, robot_radius_m: float, source_fmax_n: float = math.inf):
        self.params = params
        self.radius = float(robot_radius_m)
        self.source_fmax_n = float(source_fmax_n)
        self._search_m = params.rho0_m + self.radius
        # the display image's caches: the samples and their attraction; the known cells' repulsion
        self._att_cache: tuple[tuple, tuple[np.ndarray, np.ndarray, _Planes]] | None = None
        self._known: _KnownCells | None = None

    # -- attraction ---------------------------------------------------------------------------
    def attractive(self, x: float, y: float, goal: np.ndarray) -> tuple[float, float, float]:
        """``(U_att, Fx, Fy)`` at a point."""
        p = self.params
        dx, dy = x - float(goal[0]), y - float(goal[1])
        d = math.hypot(dx, dy)
        u, du = capped_quadratic(d, p.ka, p.d_max_m, p.q_n)
        if d <= p.d_max_m:  # du = ka*d: the pull is -ka*(dx, dy), also at the goal itself
            return u, -p.ka * dx, -p.ka * dy
        return u, -du * dx / d, -du * dy / d

    # -- the whole field at one point -----------------------------------------------------------
    def sample(self, x: float, y: float, grid: OccupancyGrid, goal: np.ndarray,
               sources: tuple[VirtualSource, ...] = ()) -> FieldSample:
        """Potential and force at ``(x, y)``."""
        p = self.params
        ua, fax, fay = self.attractive(x, y, goal)
        found = grid.nearest(x, y, self._search_m + grid.cell_m)
        ur = 0.0
        frx = fry = 0.0
        nearest = None
        clearance = math.inf
        if found is not None:
            d2, nx, ny = found
            dist = math.sqrt(d2)
            nearest = np.array([nx, ny])
            clearance = dist - self.radius
            ur, du = khatib(clearance, p.kr, p.rho0_m, p.rho_min_m)
            if du != 0.0 and dist > 0.0:
                frx = -du * (x - nx) / dist
                fry = -du * (y - ny) / dist
        us = 0.0
        fsx = fsy = 0.0
        for s in sources:
            u1, fx1, fy1 = self.source_term(x, y, s)
            us += u1
            fsx += fx1
            fsy += fy1
        out = FieldSample(ua, ur, us, np.array([fax, fay]), np.array([frx, fry]), np.array([fsx, fsy]),
                          clearance, nearest)
        out._total = np.array([fax + frx + fsx, fay + fry + fsy])  # f_total, as numpy would add the three
        return out

    def source_term(self, x: float, y: float, s: VirtualSource) -> tuple[float, float, float]:
        """``(U, Fx, Fy)`` of one virtual source at a point."""
        dx, dy = x - s.position[0], y - s.position[1]
        dist = math.hypot(dx, dy)
        rho_c = saturation_clearance(s.gain, s.influence_m, self.source_fmax_n, self.params.rho_min_m)
        u, du = khatib(dist - self.radius, s.gain, s.influence_m, rho_c)
        if du == 0.0 or dist == 0.0:
            return u, 0.0, 0.0
        return u, -du * dx / dist, -du * dy / dist

    def potential(self, x: float, y: float, grid: OccupancyGrid, goal: np.ndarray,
                  sources: tuple[VirtualSource, ...] = ()) -> float:
        """Total potential at a point."""
        return self.sample(x, y, grid, goal, sources).u

    # -- the whole image (display only) ---------------------------------------------------------
    def image(self, grid: OccupancyGrid, goal: np.ndarray, sources: tuple[VirtualSource, ...] = (), *,
              max_side: int | None = None) -> FieldImage:
        """Potential and ``-grad U`` sampled on the grid, for display (a whole-map pass: never per step).

        The samples are the cell centres, or with ``max_side`` those of every ``stride``-th cell,
        ``stride = ceil(max(nx, ny) / max_side)`` (with :data:`IMAGE_SIDE`: 2 for a 20 m world at
        0.1 m): pixel ``(r, k)`` is exactly the field at the centre of cell ``(r * stride, k * stride)``.
        The attraction is cached per (grid geometry, stride, goal) and the obstacle repulsion per map version
        (sources move it, the map does not always change; a map that only gains cells is updated from
        its new cells); both are only evaluated within reach, and kept in float64 with their float32
        rounding. Every pixel is what :meth:`sample` gives at its cell centre: the repulsion comes from
        the same nearest known cell (:class:`_KnownCells`, with :meth:`OccupancyGrid.nearest`'s
        tie-breaking); the sources are added to the float64 images where they reach, and only those
        pixels rounded again (:func:`_add_sources`).
        """
        c = grid.cell_m
        st = 1 if max_side is None else max(1, math.ceil(max(grid.nx, grid.ny) / max_side))
        rows_f, cols_f, known = self._attraction_image(grid, goal, st)
        if grid.n_occupied:
            known = self._known_image(grid, known, rows_f, cols_f, st)
        out = [plane.copy() for plane in known.f32]  # (the cached images are not changed)
        if sources:
            rho_min = self.params.rho_min_m
            terms = np.array([(s.position[0], s.position[1], s.gain, s.influence_m,
                               saturation_clearance(s.gain, s.influence_m, self.source_fmax_n, rho_min))
                              for s in sources])
            _add_sources(known.f64, *out, terms, rows_f, cols_f, st, grid.x0, grid.y0, c, self.radius)
        half = 0.5 * c * (st - 1)  # pixel centres sit on the sampled cells' centres
        return FieldImage(u=out[0], fx=out[1], fy=out[2], x0=grid.x0 - half, y0=grid.y0 - half, cell_m=c * st)

    def _known_image(self, grid: OccupancyGrid, att: _Planes, rows_f: np.ndarray, cols_f: np.ndarray,
                     st: int) -> _Planes:
        """``(U, Fx, Fy)`` of the attraction ``att`` plus the known cells' repulsion at the samples ``rows_f x
        cols_f`` (every ``st``-th cell), cached per map version (and attraction)."""
        known = self._known
        if known is None or known.grid is not grid or known.st != st:
            p = self.params
            known = self._known = _KnownCells(grid, rows_f, cols_f, st, self.radius, p.kr, p.rho0_m, p.rho_min_m)
        return known.total(att)

    def _attraction_image(self, grid: OccupancyGrid, goal: np.ndarray,
                          st: int) -> tuple[np.ndarray, np.ndarray, _Planes]:
        """``(rows, cols, images)``: the fine-cell rows and columns of the samples (every ``st``-th cell) and
        the attraction there, cached per (grid geometry, ``st``, goal)."""
        key = (grid.nx, grid.ny, grid.x0, grid.y0, grid.cell_m, st, float(goal[0]), float(goal[1]))
        cached = self._att_cache
        if cached is not None and cached[0] == key:
            return cached[1]
        p = self.params
        c = grid.cell_m
        rows_f = np.arange(0, grid.ny, st)
        cols_f = np.arange(0, grid.nx, st)
        X, Y = np.meshgrid(grid.x0 + (cols_f + 0.5) * c, grid.y0 + (rows_f + 0.5) * c)
        dx, dy = X - float(goal[0]), Y - float(goal[1])
        d = np.hypot(dx, dy)
        u, du = capped_quadratic_array(d, p.ka, p.d_max_m, p.q_n)
        scale = np.where(d <= p.d_max_m, p.ka, du / np.where(d > 0, d, 1.0))  # the scalar path's force
        images = _Planes.of(np.stack((u, -scale * dx, -scale * dy)))
        self._att_cache = (key, (rows_f, cols_f, images))
        return rows_f, cols_f, images


class _Planes(NamedTuple):
    """Images ``(U, Fx, Fy)``, stacked as planes ``[0]``, ``[1]``, ``[2]``: ``f64``, and ``f32``, the same rounded to
    float32 as :meth:`PotentialField.image` returns them (kept, so that unchanged pixels are not rounded again)."""

    f64: np.ndarray
    f32: np.ndarray

    @staticmethod
    def of(f64: np.ndarray) -> _Planes:
        """The planes ``f64`` and their rounding."""
        return _Planes(f64, f64.astype(np.float32))


class _KnownCells:
    """The known cells' repulsion at the display samples of one grid, kept up to date as its map changes.

    For every sample it keeps its nearest known cell as :meth:`~ebapf_sim.grid.OccupancyGrid.nearest`
    picks it there (the best cell's key: integer and floating-point squared distance, row, column; see
    :func:`_nearest_known`) and its centre. A map that only gains cells (hits-only) is updated from the
    cells added since the last update, each of which can only change the samples within ``n`` cells of it
    (:func:`_nearest_update`); any other change (a forgetting map clears cells) is recomputed whole. The
    Khatib term is then evaluated where the nearest cell changed, with :meth:`PotentialField.sample`'s
    operations (:func:`_known_at`), so each pixel is that sample's repulsion, bit for bit.
    """

    def __init__(self, grid: OccupancyGrid, rows_f: np.ndarray, cols_f: np.ndarray, st: int, radius: float,
                 kr: float, rho0: float, rho_min: float):
        self.grid, self.st, self.rows, self.cols = grid, st, rows_f, cols_f
        self.radius, self.kr, self.rho0, self.rho_min = radius, kr, rho0, rho_min
        self.n = math.ceil((rho0 + radius) / grid.cell_m)  # a cell more than n cells away on an axis is beyond reach
        shape = (rows_f.shape[0], cols_f.shape[0])
        size = shape[0] * shape[1]
        c = grid.cell_m
        # the samples' coordinates, as sample() gets them (a cell centre), flat in row-major order
        self.x = np.tile(grid.x0 + (cols_f + 0.5) * c, shape[0])
        self.y = np.repeat(grid.y0 + (rows_f + 0.5) * c, shape[1])
        self.key = np.empty(size, np.int64)  # per sample: the best cell's key, then its centre
        self.d2, self.row, self.col = np.empty(size), np.empty(size, np.int64), np.empty(size, np.int64)
        self.cx, self.cy = np.empty(size), np.empty(size)
        self._changed = np.empty(size, np.int64)  # scratch: the samples an update changed
        self._mark = np.zeros(size, bool)
        self.images = np.zeros((3, *shape))  # U_rep, Fx, Fy
        self._total: _Planes | None = None  # the attraction _att plus images
        self._att: _Planes | None = None
        self.version = -1
        self.cells = 0  # the grid's occupied cells taken in (hits-only: a prefix of occupied_centers)

    def total(self, att: _Planes) -> _Planes:
        """``(U, Fx, Fy)``: the attraction images ``att`` plus the known cells' repulsion of the grid's current
        map. The repulsion, the sums and their rounding are updated where the nearest cell changed (the sums
        everywhere for another attraction, and everything when the map is taken in whole)."""
        g = self.grid
        moved = g.version != self.version
        whole = moved and (self.version < 0 or g.forget)  # else only new cells since: the samples near them
        if whole:
            self.key[:] = self.n * self.n + 1  # no cell: no repulsion until one is found
            self.images[:] = 0.0
        if whole or att is not self._att:
            self._total, self._att = _Planes.of(att.f64 + self.images), att
        if moved:
            m = self._nearest_whole() if whole else self._nearest_new()
            _known_at(self._changed[:m], self.x, self.y, self.cx, self.cy, self.d2, self.radius, self.kr,
                      self.rho0, self.rho_min, self.images, att.f64, self._total.f64, self._total.f32)
            self.version, self.cells = g.version, g.n_occupied
        return self._total

    def _nearest_new(self) -> int:
        """Take the cells added since the last update into the samples' nearest cells; the changed samples are
        ``_changed[:m]`` (``m`` returned)."""
        g = self.grid
        return _nearest_update(self.rows, self.cols, self.st, self.n, g.x0, g.y0, g.cell_m, g.nx, g.ny,
                               g.occupied_centers[self.cells:], self.key, self.d2, self.row, self.col, self.cx,
                               self.cy, self._changed, self._mark)

    def _nearest_whole(self) -> int:
        """Find every sample's nearest cell in the whole map (``key`` reset beforehand); the samples that have one
        are ``_changed[:m]`` (``m`` returned)."""
        g = self.grid
        by0, by1, bx0, bx1 = g.bbox if g.n_occupied else (0, 0, 0, 0)
        n = self.n
        y0, y1, x0, x1 = max(by0 - n, 0), min(by1 + n, g.ny), max(bx0 - n, 0), min(bx1 + n, g.nx)
        return _nearest_known(g.occ, y0, y1, x0, x1, self.rows, self.cols, n, g.x0, g.y0, g.cell_m, self.key,
                              self.d2, self.row, self.col, self.cx, self.cy, self._changed)


# -- compiled kernels (display only) --------------------------------------------------------------------
@njit
def _better(key: int, d: float, r: int, c: int, bkey: int, bd: float, br: int, bc: int) -> bool:  # pragma: no cover
    """Whether cell ``(r, c)`` at integer squared distance ``key`` (in cells) and squared distance ``d`` (m**2)
    from a sample is nearer than the best one so far, as :meth:`~ebapf_sim.grid.OccupancyGrid.nearest` decides.

    The grid's search keeps the first cell in row-major order among equal squared distances ``d``. The
    integer distance decides between cells at different distances (their squared distances differ by at
    least one squared cell, far above rounding); ``d``, then the row and the column decide between cells
    at the same one.
    """
    return key < bkey or (key == bkey and (d < bd or (d == bd and (r < br or (r == br and c < bc)))))


@njit
def _nearest_known(occ: np.ndarray, y0: int, y1: int, x0: int, x1: int, rows: np.ndarray, cols: np.ndarray,
                   n: int, gx0: float, gy0: float, cell: float, key: np.ndarray, d2: np.ndarray, brow: np.ndarray,
                   bcol: np.ndarray, bx: np.ndarray, by: np.ndarray, found: np.ndarray) -> int:  # pragma: no cover
    """The nearest occupied cell of every sample cell ``(rows[i], cols[j])`` (at its centre), as
    :meth:`~ebapf_sim.grid.OccupancyGrid.nearest` picks it there (see :func:`_better`; squared distances
    with its arithmetic, ``(cx - x) ** 2 + (cy - y) ** 2`` on world centres); only cells at most ``n`` cells
    away along each axis and within ``n`` cells count. The crop ``occ[y0:y1, x0:x1]`` holds every occupied
    cell and the samples near one; ``rows`` and ``cols`` ascend.

    For a sample that has such a cell (flat index ``f = i * len(cols) + j``, listed in ``found[:m]``, ``m``
    returned) it writes the cell's key (``key[f]``: integer squared distance in cells, ``d2[f]``, ``brow[f]``,
    ``bcol[f]``) and centre ``(bx, by)[f]``; the others are left as they are.

    How: for each sampled row, the row distance from each of its cells to the nearest occupied cell above
    and below in its column (:func:`_column_distances`). A sample then looks at the columns ``a`` away,
    outwards from the nearest column that has a cell within ``n`` rows, while ``a**2`` can still beat the
    best integer squared distance ``a**2 + g**2`` found.
    """
    h, w = y1 - y0, x1 - x0
    up, down = _column_distances(occ, y0, y1, x0, x1, rows, n)
    near = np.empty(w, np.int64)  # columns from each cell to the nearest column with a cell within n rows
    limit = n * n
    m = 0
    for i in range(rows.shape[0]):
        r = rows[i] - y0
        if r < 0 or r >= h:
            continue
        _columns_to_nearest(up[i], down[i], n, near)
        y = gy0 + (rows[i] + 0.5) * cell
        for j in range(cols.shape[0]):
            c = cols[j] - x0
            if c < 0 or c >= w or near[c] > n:  # outside the crop, or no cell within n cells
                continue
            x = gx0 + (cols[j] + 0.5) * cell
            best_int = limit + 1  # no cell yet
            best = math.inf
            br = bc = -1
            px = py = 0.0
            for a in range(near[c], n + 1):  # columns a away, outwards, while a**2 can still beat the best
                if a * a > best_int:
                    break
                for t in range(2 if a else 1):  # the column a to the left, then the one a to the right
                    cc = c - a if t == 0 else c + a
                    if cc < 0 or cc >= w:
                        continue
                    gu, gd = up[i, cc], down[i, cc]
                    g = min(gu, gd)
                    k = a * a + g * g
                    if g > n or k > best_int:
                        continue
                    for side in range(2):  # the cell above, then the one below (one cell when g == 0)
                        if (side == 0 and gu != g) or (side == 1 and (gd != g or g == 0)):
                            continue
                        rr = y0 + (r - g if side == 0 else r + g)  # the cell, in grid indices
                        cg = x0 + cc
                        cx = gx0 + (cg + 0.5) * cell
                        cy = gy0 + (rr + 0.5) * cell
                        d = (cx - x) ** 2 + (cy - y) ** 2
                        if _better(k, d, rr, cg, best_int, best, br, bc):
                            best_int, best, br, bc, px, py = k, d, rr, cg, cx, cy
            if best_int <= limit:
                f = i * cols.shape[0] + j
                key[f], d2[f], brow[f], bcol[f], bx[f], by[f] = best_int, best, br, bc, px, py
                found[m] = f
                m += 1
    return m


@njit
def _nearest_update(rows: np.ndarray, cols: np.ndarray, st: int, n: int, gx0: float, gy0: float, cell: float,
                    nx: int, ny: int, new: np.ndarray, key: np.ndarray, d2: np.ndarray, brow: np.ndarray,
                    bcol: np.ndarray, bx: np.ndarray, by: np.ndarray, changed: np.ndarray,
                    mark: np.ndarray) -> int:  # pragma: no cover - compiled
    """Take the new occupied cells, whose centres are the rows of ``new``, into the samples' nearest cells kept by
    :func:`_nearest_known` (the same arrays, candidates and comparison): each new cell is compared with the
    best cell of every sample within ``n`` cells of it. The samples are every ``st``-th row and column
    (``rows[i] == i * st``) of an ``ny x nx`` grid. Writes the samples that changed to ``changed[:m]`` (each
    once; ``mark`` is all False on entry and on return) and returns ``m``."""
    limit = n * n
    ncols = cols.shape[0]
    inv = 1.0 / cell
    m = 0
    for t in range(new.shape[0]):
        # the cell holding the centre, as OccupancyGrid.cell_of finds it (truncated, then clipped)
        cj = min(max(int((new[t, 0] - gx0) * inv), 0), nx - 1)
        ci = min(max(int((new[t, 1] - gy0) * inv), 0), ny - 1)
        cx = gx0 + (cj + 0.5) * cell
        cy = gy0 + (ci + 0.5) * cell
        i0, i1 = max(-((n - ci) // st), 0), min((ci + n) // st + 1, rows.shape[0])  # rows ci - n .. ci + n
        j0, j1 = max(-((n - cj) // st), 0), min((cj + n) // st + 1, ncols)
        for i in range(i0, i1):
            dy = rows[i] - ci
            y = gy0 + (rows[i] + 0.5) * cell
            for j in range(j0, j1):
                dx = cols[j] - cj
                k = dx * dx + dy * dy
                if k > limit:
                    continue
                x = gx0 + (cols[j] + 0.5) * cell
                d = (cx - x) ** 2 + (cy - y) ** 2
                f = i * ncols + j
                if _better(k, d, ci, cj, key[f], d2[f], brow[f], bcol[f]):
                    key[f], d2[f], brow[f], bcol[f], bx[f], by[f] = k, d, ci, cj, cx, cy
                    if not mark[f]:
                        mark[f] = True
                        changed[m] = f
                        m += 1
    for t in range(m):
        mark[changed[t]] = False
    return m


@njit
def _column_distances(occ: np.ndarray, y0: int, y1: int, x0: int, x1: int, rows: np.ndarray,
                      n: int) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover - compiled
    """``(up, down)``: for each sampled row ``rows[i]`` inside the crop ``occ[y0:y1, x0:x1]`` and each column
    ``c`` of the crop, how many rows up (``up[i, c]``) and down (``down[i, c]``) the nearest occupied cell of
    that column is (0: the cell itself), ``n + 1`` when it is farther than ``n`` (one sweep each way)."""
    h, w = y1 - y0, x1 - x0
    far = n + 1
    up = np.empty((rows.shape[0], w), np.int64)  # rows outside the crop are left unset
    down = np.empty((rows.shape[0], w), np.int64)
    g = np.empty(w, np.int64)  # the running distance of each column (element loops: quicker to compile)
    for c in range(w):
        g[c] = far
    i = 0
    for r in range(h):  # downwards: the distance to the nearest occupied cell above, per column
        for c in range(w):
            g[c] = 0 if occ[y0 + r, x0 + c] else min(g[c] + 1, far)
        while i < rows.shape[0] and rows[i] <= y0 + r:
            if rows[i] == y0 + r:
                for c in range(w):
                    up[i, c] = g[c]
            i += 1
    for c in range(w):
        g[c] = far
    i = rows.shape[0] - 1
    for r in range(h - 1, -1, -1):  # upwards: the nearest one below
        for c in range(w):
            g[c] = 0 if occ[y0 + r, x0 + c] else min(g[c] + 1, far)
        while i >= 0 and rows[i] >= y0 + r:
            if rows[i] == y0 + r:
                for c in range(w):
                    down[i, c] = g[c]
            i -= 1
    return up, down


@njit
def _columns_to_nearest(up: np.ndarray, down: np.ndarray, n: int, out: np.ndarray) -> None:  # pragma: no cover
    """``out[c]``: how many columns from ``c`` the nearest column with an occupied cell within ``n`` rows is
    (``n + 1`` when it is farther than ``n``), from one row's :func:`_column_distances` (a sweep each way)."""
    w = up.shape[0]
    far = n + 1
    d = far
    for c in range(w):
        d = 0 if min(up[c], down[c]) <= n else min(d + 1, far)
        out[c] = d
    d = far
    for c in range(w - 1, -1, -1):
        d = 0 if min(up[c], down[c]) <= n else min(d + 1, far)
        out[c] = min(out[c], d)


@njit
def _khatib_at(rho: float, k: float, rho0: float, rho_c: float) -> tuple[float, float]:  # pragma: no cover
    """:func:`khatib`'s ``(U, dU/drho)`` at clearance ``rho``, as the display image computes it: the same
    values, except that beyond ``rho0`` the derivative is ``-0.0`` (it is ``-k * 0 / r**2``), so that a term
    out of reach still adds ``+-0.0`` to a pixel exactly as the image always has."""
    r = max(rho, rho_c)
    a = 1.0 / r - 1.0 / rho0 if rho < rho0 else 0.0
    u = 0.5 * k * a * a
    du = -k * a / (r * r)
    if rho < rho_c:  # the tangent continuation
        u = u + du * (rho - rho_c)
    return u, du


@njit
def _known_at(at: np.ndarray, x: np.ndarray, y: np.ndarray, cx: np.ndarray, cy: np.ndarray, d2: np.ndarray,
              radius: float, k: float, rho0: float, rho_min: float, images: np.ndarray, att: np.ndarray,
              total: np.ndarray, rounded: np.ndarray) -> None:  # pragma: no cover - compiled
    """At the samples ``at`` (flat indices into the samples ``(x, y)``: pixel ``divmod(f, width)``): the known
    cells' Khatib term from their nearest cells' centres ``(cx, cy)`` at squared distances ``d2``, written to
    the planes ``U, Fx, Fy`` of ``images`` (:meth:`PotentialField.sample`'s repulsion, ``-du * offset / dist``,
    with no push beyond reach (``du == 0``) nor on the cell itself); then ``total = att + images`` there, and
    ``rounded`` = ``total`` in float32."""
    for t in range(at.shape[0]):
        f = at[t]
        i, j = divmod(f, images.shape[2])
        ox, oy = x[f] - cx[f], y[f] - cy[f]
        dist = math.sqrt(d2[f])
        ur, du = _khatib_at(dist - radius, k, rho0, rho_min)
        push = du != 0.0 and dist > 0.0
        images[0, i, j] = ur
        images[1, i, j] = -du * ox / dist if push else 0.0
        images[2, i, j] = -du * oy / dist if push else 0.0
        for plane in range(3):
            total[plane, i, j] = att[plane, i, j] + images[plane, i, j]
            rounded[plane, i, j] = np.float32(total[plane, i, j])


@njit
def _add_sources(known: np.ndarray, u: np.ndarray, fx: np.ndarray, fy: np.ndarray, terms: np.ndarray,
                 rows: np.ndarray, cols: np.ndarray, st: int, gx0: float, gy0: float, cell: float,
                 radius: float) -> None:  # pragma: no cover - compiled
    """Add the virtual sources to the float64 image planes ``known`` (U, Fx, Fy) where they reach, and write
    those pixels, rounded to float32, into ``u``, ``fx``, ``fy`` (which hold ``known`` rounded elsewhere).

    Source ``s`` is ``terms[s] = (x, y, gain, influence_m, rho_c)``; sample ``(r, k)`` is the centre of cell
    ``(rows[r], cols[k])``, every ``st``-th cell of a grid of ``cell``-sized cells from ``(gx0, gy0)``. Every
    sample of a source's box (about its reach ``influence_m + radius`` along both axes: :func:`_source_box`)
    gets, source after source, its :func:`_khatib_at` term at clearance ``dist - radius``: ``U += u``,
    ``F += -du / dist * offset`` (nothing at the source itself), ``offset`` being the sample's from the source
    and ``dist`` its length. The pixels of the boxes' bounding box are rounded again (those no source
    reaches are rounded to what they hold).
    """
    n = terms.shape[0]
    boxes = np.empty((n, 4), np.int64)  # rows r0:r1, columns k0:k1
    r_lo, r_hi, k_lo, k_hi = rows.shape[0], 0, cols.shape[0], 0
    for s in range(n):
        r0, r1, k0, k1 = _source_box(terms[s, 0], terms[s, 1], terms[s, 3] + radius, rows.shape[0],
                                     cols.shape[0], st, gx0, gy0, cell)
        boxes[s, 0], boxes[s, 1], boxes[s, 2], boxes[s, 3] = r0, r1, k0, k1
        if r0 < r1 and k0 < k1:
            r_lo, r_hi, k_lo, k_hi = min(r_lo, r0), max(r_hi, r1), min(k_lo, k0), max(k_hi, k1)
    for r in range(r_lo, r_hi):
        y = gy0 + (rows[r] + 0.5) * cell
        for k in range(k_lo, k_hi):
            x = gx0 + (cols[k] + 0.5) * cell
            su, sfx, sfy = known[0, r, k], known[1, r, k], known[2, r, k]
            for s in range(n):
                if boxes[s, 0] <= r < boxes[s, 1] and boxes[s, 2] <= k < boxes[s, 3]:
                    ox, oy = x - terms[s, 0], y - terms[s, 1]
                    dist = math.hypot(ox, oy)
                    us, du = _khatib_at(dist - radius, terms[s, 2], terms[s, 3], terms[s, 4])
                    g = -du / dist if dist > 0.0 else 0.0
                    su += us
                    sfx += g * ox
                    sfy += g * oy
            u[r, k], fx[r, k], fy[r, k] = np.float32(su), np.float32(sfx), np.float32(sfy)


@njit
def _source_box(x: float, y: float, reach: float, n_rows: int, n_cols: int, st: int, gx0: float, gy0: float,
                cell: float) -> tuple[int, int, int, int]:  # pragma: no cover - compiled
    """``(r0, r1, k0, k1)``: the samples (rows ``r0:r1``, columns ``k0:k1``, clipped to the image; empty when
    none) whose cell centre is within ``reach`` of ``(x, y)`` along each axis (sample ``k``'s centre is
    ``g0 + (k * st + 0.5) * cell``): every sample :meth:`PotentialField.sample` gives a term of the source."""
    step = cell * st
    half = 0.5 * cell
    k0 = max(math.ceil((x - reach - gx0 - half) / step), 0)
    k1 = min(math.floor((x + reach - gx0 - half) / step) + 1, n_cols)
    r0 = max(math.ceil((y - reach - gy0 - half) / step), 0)
    r1 = min(math.floor((y + reach - gy0 - half) / step) + 1, n_rows)
    return r0, r1, k0, k1
