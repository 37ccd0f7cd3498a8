"""The artificial potential field: pure numpy/scipy, no physics.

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

import numpy as np

from ebapf_sim.grid import OccupancyGrid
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


def khatib_array(rho: np.ndarray, k: float, rho0: float, rho_c: float) -> tuple[np.ndarray, np.ndarray]:
    """Vectorised :func:`khatib`."""
    r = np.maximum(rho, rho_c)
    a = np.where(rho < rho0, 1.0 / r - 1.0 / rho0, 0.0)
    u = 0.5 * k * a * a
    du = -k * a / (r * r)
    below = rho < rho_c
    if below.any():
        u = np.where(below, u + du * (rho - rho_c), u)
    return u, du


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
        """Potential and ``-grad U`` sampled on the grid, for display (a distance transform: never per step).

        The samples are the cell centres, or with ``max_side`` those of every ``stride``-th cell,
        ``stride = ceil(max(nx, ny) / max_side)`` (with :data:`IMAGE_SIDE`: 2 for a 20 m world at
        0.1 m): pixel ``(r, k)`` is exactly the field at the centre of cell ``(r * stride, k * stride)``.
        The attraction is cached per (grid geometry, goal) and the obstacle repulsion per map version
        (sources move it, the map does not always change); both are only evaluated within reach.
        """
        p = self.params
        c = grid.cell_m
        st = 1 if max_side is None else max(1, math.ceil(max(grid.nx, grid.ny) / max_side))
        rows_f = np.arange(0, grid.ny, st)  # fine-cell rows and columns of the samples
        cols_f = np.arange(0, grid.nx, st)
        base = self._attraction_image(grid, goal, rows_f, cols_f)
        u, fx, fy = base[0].copy(), base[1].copy(), base[2].copy()
        if grid.n_occupied:
            # cells farther than the reach from the known cells' bounding box feel no repulsion
            reach = p.rho0_m + self.radius
            m = int(math.ceil(reach / c)) + 1
            by0, by1, bx0, bx1 = grid.bbox
            y0, y1, x0, x1 = max(by0 - m, 0), min(by1 + m, grid.ny), max(bx0 - m, 0), min(bx1 + m, grid.nx)
            key = (grid.version, st)
            cached = getattr(self, "_rep_cache", None)
            if cached is None or cached[0] is not grid or cached[1] != key:  # a new map, or it changed
                from scipy import ndimage  # display only: imported when an image is first drawn

                # the nearest known cell of every cell (scipy's feature transform); distances only at the samples
                ft = ndimage.distance_transform_edt(~grid.occ[y0:y1, x0:x1], return_distances=False,
                                                    return_indices=True)
                ry = rows_f[(rows_f >= y0) & (rows_f < y1)] - y0
                rx = cols_f[(cols_f >= x0) & (cols_f < x1)] - x0
                # the samples are every st-th cell: a strided view, not a gather
                sub = (slice(ry[0], None, st), slice(rx[0], None, st)) if ry.size and rx.size else np.ix_(ry, rx)
                iy, ix = ft[0][sub], ft[1][sub]
                dy = (iy - ry[:, None]).astype(np.float64)
                dx = (ix - rx[None, :]).astype(np.float64)
                rr, cc = np.nonzero(np.sqrt(dy * dy + dx * dx) * c < reach)  # sqrt of exact integers: scipy's
                fr, fc = ry[rr], rx[cc]  # crop-relative fine indices of the samples within reach
                ox = (fc - ix[rr, cc]) * c
                oy = (fr - iy[rr, cc]) * c
                rep = (np.zeros_like(u), np.zeros_like(u), np.zeros_like(u))
                self._add_radial(*rep, (fr + y0) // st, (fc + x0) // st, ox, oy, p.kr, p.rho0_m, p.rho_min_m)
                self._rep_cache = cached = (grid, key, rep)
            u += cached[2][0]
            fx += cached[2][1]
            fy += cached[2][2]
        for s in sources:
            reach = s.influence_m + self.radius
            k0 = max(math.ceil((s.position[0] - reach - grid.x0) / (c * st)), 0)
            k1 = min(math.floor((s.position[0] + reach - grid.x0) / (c * st)) + 1, cols_f.shape[0])
            r0 = max(math.ceil((s.position[1] - reach - grid.y0) / (c * st)), 0)
            r1 = min(math.floor((s.position[1] + reach - grid.y0) / (c * st)) + 1, rows_f.shape[0])
            if k0 >= k1 or r0 >= r1:
                continue
            rr, kk = np.mgrid[r0:r1, k0:k1]
            rr, kk = rr.ravel(), kk.ravel()
            ox = grid.x0 + (cols_f[kk] + 0.5) * c - s.position[0]
            oy = grid.y0 + (rows_f[rr] + 0.5) * c - s.position[1]
            rho_c = saturation_clearance(s.gain, s.influence_m, self.source_fmax_n, p.rho_min_m)
            self._add_radial(u, fx, fy, rr, kk, ox, oy, s.gain, s.influence_m, rho_c)
        half = 0.5 * c * (st - 1)  # pixel centres sit on the sampled cells' centres
        return FieldImage(u=u.astype(np.float32), fx=fx.astype(np.float32), fy=fy.astype(np.float32),
                          x0=grid.x0 - half, y0=grid.y0 - half, cell_m=c * st)

    def _add_radial(self, u: np.ndarray, fx: np.ndarray, fy: np.ndarray, rows: np.ndarray, cols: np.ndarray,
                    ox: np.ndarray, oy: np.ndarray, k: float, rho0: float, rho_c: float) -> None:
        """Add a Khatib term around points at offsets ``(ox, oy)`` from the distinct cells ``(rows, cols)``.

        ``u``, ``fx`` and ``fy`` are this module's own C-contiguous images (updated through flat views).
        """
        dist = np.hypot(ox, oy)
        ur, du = khatib_array(dist - self.radius, k, rho0, rho_c)
        with np.errstate(invalid="ignore", divide="ignore"):
            g = np.where(dist > 0, -du / np.where(dist > 0, dist, 1.0), 0.0)
        at = rows * u.shape[1] + cols  # the cells as flat indices (distinct): one gather-add per image
        u.reshape(-1)[at] += ur
        fx.reshape(-1)[at] += g * ox
        fy.reshape(-1)[at] += g * oy

    def _attraction_image(self, grid: OccupancyGrid, goal: np.ndarray, rows_f: np.ndarray,
                          cols_f: np.ndarray) -> tuple[np.ndarray, ...]:
        key = (grid.nx, grid.ny, grid.x0, grid.y0, grid.cell_m, rows_f.shape[0], cols_f.shape[0],
               float(goal[0]), float(goal[1]))
        cached = getattr(self, "_att_cache", None)
        if cached is not None and cached[0] == key:
            return cached[1]
        p = self.params
        c = grid.cell_m
        X, Y = np.meshgrid(grid.x0 + (cols_f + 0.5) * c, grid.y0 + (rows_f + 0.5) * c)
        dx, dy = X - float(goal[0]), Y - float(goal[1])
        d = np.hypot(dx, dy)
        u, du = capped_quadratic_array(d, p.ka, p.d_max_m, p.q_n)
        scale = np.where(d <= p.d_max_m, p.ka, du / np.where(d > 0, d, 1.0))  # the scalar path's force
        images = (u, -scale * dx, -scale * dy)
        self._att_cache = (key, images)
        return images
