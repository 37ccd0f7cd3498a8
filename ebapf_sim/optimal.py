"""Shortest collision-free path of the robot's disc on the *true* world: the benchmark's yardstick.

Method (exact visibility graph over configuration-space obstacles):

1. The robot (a disc of radius ``r``) becomes a point by inflating every obstacle polygon by ``r``
   (Minkowski sum with the disc) and shrinking the bounds box by ``r``. The round joins of the
   inflation are polygons that *circumscribe* the true arcs: shapely buffers by ``d`` with ``q``
   segments per quarter circle (quantum ``pi / (2 q)``). GEOS rounds the number of segments of a
   fillet to the nearest integer, so one segment may span up to 1.5 quanta; its chord then lies
   ``d cos(3 pi / (8 q))`` from the corner, hence ``d = r / cos(3 pi / (8 q))``. The approximate
   C-obstacle contains the true one (paths never cut corners) and lies inside the inflation by ``d``.
2. Nodes are the start, the goal and the boundary vertices of that approximate free region where
   the boundary turns away from free space (convex obstacle corners); reflex corners never lie on
   shortest paths.
3. Candidate edges join node pairs whose segment is locally tangent at both ring vertices (a
   necessary condition for lying on a shortest path; vectorised over all pairs). A candidate is kept
   if it is *truly* collision-free: its distance to the true obstacle polygons is at least
   ``r - 1e-9`` m (shapely 2 ``dwithin`` on the prepared union; every node lies in the convex
   shrunk bounds box, so the border needs no test). Dijkstra (``scipy.sparse.csgraph``) on the rest.

Accuracy: every edge is truly collision-free, and the graph contains the exact visibility graph of
the approximate (polygonal) free space, so the returned length ``L`` satisfies ``L* <= L <= L*_d``,
where ``L*`` is the true optimum for radius ``r`` and ``L*_d`` the optimum for radius ``d`` (up to
the ``1e-9`` m tolerance). Around an arc of turning angle ``theta`` the polygonal detour is at most
``d * theta`` versus the exact ``r * theta``, so the excess is at most ``(d - r) * Theta`` where
``Theta`` is the total turning of the path: with the default ``q = 16`` that is
``sec(3 pi / 128) - 1 = 0.27 %`` of the arc length (``6.8e-4`` m per radian of turning for
``r = 0.25`` m), and exactly zero when the straight line is free. A gap whose width lies between
``2 r`` and ``2 d`` may be reported closed; worlds should not rely on passages that tight. Obstacles
are the spec's own polygons (a ``circle`` is its 32-gon), so the optimum is measured on exactly
what the simulator collides with. Cost: ``O(V^2)`` tangency tests for ``V`` corner nodes (about 80
per disc obstacle), e.g. ~0.3 s for 50 obstacles.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import shapely
from scipy.sparse import coo_array
from scipy.sparse.csgraph import dijkstra
from shapely.geometry import box
from shapely.geometry.polygon import orient

from ebapf_sim.world import WorldSpec

__all__ = ["QUAD_SEGS", "OptimalPath", "free_region", "inflation_radius", "optimal_length", "optimal_path"]

QUAD_SEGS = 16
"""Segments per quarter circle of the inflated corners (default accuracy, see the module doc)."""

_TOL_M = 1e-9  # an edge may come this much closer than the robot radius to an obstacle
_CHUNK = 1 << 21  # node pairs examined per vectorised batch


@dataclass(frozen=True, slots=True, eq=False)
class OptimalPath:
    """The shortest collision-free path of the robot's centre.

    Attributes:
        length_m: Path length in metres, or ``None`` if the goal cannot be reached.
        waypoints: ``(K, 2)`` read-only array from start to goal (empty ``(0, 2)`` if unreachable).
    """

    length_m: float | None
    waypoints: np.ndarray

    @property
    def solvable(self) -> bool:
        """Whether a collision-free path exists."""
        return self.length_m is not None


def inflation_radius(radius_m: float, quad_segs: int = QUAD_SEGS) -> float:
    """Buffer distance whose ``quad_segs`` polygonal arcs circumscribe a circle of ``radius_m``."""
    return radius_m / math.cos(3 * math.pi / (8 * quad_segs))


def free_region(world: WorldSpec, *, quad_segs: int = QUAD_SEGS) -> shapely.Geometry:
    """Conservative free configuration space (positions of the robot's centre).

    Args:
        world: The world.
        quad_segs: Segments per quarter circle of the inflated corners.

    Returns:
        A (multi)polygon contained in the true free space, within ``inflation_radius - r`` of it
        (the start or goal may lie just outside it when their clearance is below that).
    """
    r = world.robot.radius_m
    xmin, ymin, xmax, ymax = world.bounds
    border = box(xmin + r, ymin + r, xmax - r, ymax - r)
    polys = list(world.obstacle_polygons())
    if not polys:
        return border
    cobs = shapely.union_all(shapely.buffer(polys, inflation_radius(r, quad_segs), quad_segs=quad_segs))
    return shapely.remove_repeated_points(border.difference(cobs), 1e-10)


def _corners(region: shapely.Geometry) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Boundary vertices where the free region is locally non-convex, with their ring neighbours."""
    pts, prev, nxt = [], [], []
    for poly in shapely.get_parts(region):
        poly = orient(poly, 1.0)  # free space on the left of every ring
        for ring in (poly.exterior, *poly.interiors):
            c = np.asarray(ring.coords)[:-1]
            p, n = np.roll(c, 1, axis=0), np.roll(c, -1, axis=0)
            a, b = c - p, n - c
            keep = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0] < 0  # right turn: an obstacle corner
            pts.append(c[keep])
            prev.append(p[keep])
            nxt.append(n[keep])
    if not pts:
        return (np.empty((0, 2)),) * 3
    return np.concatenate(pts), np.concatenate(prev), np.concatenate(nxt)


def _unit(v: np.ndarray) -> np.ndarray:
    norm = np.hypot(v[:, 0], v[:, 1])[:, None]
    return np.divide(v, norm, out=np.zeros_like(v), where=norm > 0)


def _candidate_pairs(nodes: np.ndarray, prev: np.ndarray, nxt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs ``i < j`` whose segment is locally tangent at both ends.

    The line through ring vertex ``a`` towards ``b`` must leave both ring neighbours of ``a`` on one
    side: ``cross(b - a, u) * cross(b - a, v) >= 0`` for the unit directions ``u``, ``v`` to them
    (start and goal have ``u = v = 0`` and always pass); the tolerance only ever admits more pairs.
    Dense element-wise blocks (no BLAS: its threads thrash when episodes run in parallel).
    """
    n = len(nodes)
    pu = _unit(prev - nodes)[:, ::-1] * [1.0, -1.0]  # perp(w) = (wy, -wx): cross(d, w) = d . perp(w)
    pv = _unit(nxt - nodes)[:, ::-1] * [1.0, -1.0]
    tol = -1e-9 * float(np.ptp(nodes, axis=0).max()) ** 2
    x, y = nodes[:, 0], nodes[:, 1]
    iu, ju = [], []
    rows = max(1, _CHUNK // max(n, 1))
    for i0 in range(0, n, rows):
        i1 = min(n, i0 + rows)
        dx = x[None, i0:] - x[i0:i1, None]  # columns start at i0: only j > i is kept
        dy = y[None, i0:] - y[i0:i1, None]
        ok = np.triu(np.ones(dx.shape, dtype=bool), k=1)
        for sl, axis in ((slice(i0, i1), 1), (slice(i0, None), 0)):  # tangency at row, column node
            ux, uy, vx, vy = (np.expand_dims(w[sl], axis) for w in (*pu.T, *pv.T))
            cu = dx * ux
            cu += dy * uy
            cv = dx * vx
            cv += dy * vy
            cu *= cv
            ok &= cu >= tol
        ii, jj = np.nonzero(ok)
        iu.append(ii + i0)
        ju.append(jj + i0)
    return np.concatenate(iu), np.concatenate(ju)


def _solve(world: WorldSpec, quad_segs: int) -> OptimalPath:
    start = np.asarray(world.robot.start, dtype=float)
    goal = np.asarray(world.goal.position, dtype=float)
    obstacles = shapely.union_all(world.obstacle_polygons())
    shapely.prepare(obstacles)
    clear = world.robot.radius_m - _TOL_M

    def visible(a: np.ndarray, b: np.ndarray) -> np.ndarray:  # exact test against the true obstacles
        return ~shapely.dwithin(obstacles, shapely.linestrings(np.stack([a, b], axis=-2)), clear)

    if np.array_equal(start, goal) or visible(start, goal):
        return _result(math.dist(start, goal), np.stack([start, goal]))
    region = free_region(world, quad_segs=quad_segs)
    corners, prev, nxt = _corners(region)
    nodes = np.concatenate([[start, goal], corners])
    pad = np.full((2, 2), np.nan)
    prev, nxt = np.concatenate([pad, prev]), np.concatenate([pad, nxt])
    i, j = _candidate_pairs(nodes, prev, nxt)
    # An endpoint closer than d to an obstacle lies inside the approximation, where the tangency
    # filter at the far end does not apply: try it against every node.
    for end in (0, 1):
        if not region.covers(shapely.points(nodes[end])):
            i = np.concatenate([i, np.full(len(nodes) - 2, end)])
            j = np.concatenate([j, np.arange(2, len(nodes))])
    i, j = np.unique(np.stack([i, j]), axis=1)
    ok = visible(nodes[i], nodes[j])
    i, j = i[ok], j[ok]
    w = np.maximum(np.hypot(*(nodes[i] - nodes[j]).T), 1e-12)  # explicit zeros are not edges
    graph = coo_array((w, (i, j)), shape=(len(nodes), len(nodes))).tocsr()
    dist, pred = dijkstra(graph, directed=False, indices=0, return_predecessors=True)
    if not np.isfinite(dist[1]):
        return _result(None, np.empty((0, 2)))
    path = [1]
    while path[-1] != 0:
        path.append(int(pred[path[-1]]))
    return _result(float(dist[1]), nodes[path[::-1]])


def _result(length: float | None, waypoints: np.ndarray) -> OptimalPath:
    waypoints = np.array(waypoints, dtype=float)
    waypoints.flags.writeable = False
    return OptimalPath(length_m=length, waypoints=waypoints)


_solve_cached = lru_cache(maxsize=64)(_solve)


def optimal_path(world: WorldSpec, *, quad_segs: int = QUAD_SEGS) -> OptimalPath:
    """Shortest collision-free path of the robot's centre from start to goal.

    Results are memoised per ``(world, quad_segs)`` (at most 64 entries).

    Args:
        world: The (validated) world; its obstacle polygons are the truth.
        quad_segs: Segments per quarter circle of the inflated corners; the relative error on arc
            portions of the path is ``sec(3 pi / (8 quad_segs)) - 1`` (0.27 % for the default 16).

    Returns:
        The path; ``length_m`` is ``None`` when the goal is unreachable.
    """
    try:
        hash(world)
    except TypeError:  # an unhashable spec: compute without the memo
        return _solve(world, quad_segs)
    return _solve_cached(world, quad_segs)


def optimal_length(world: WorldSpec, *, quad_segs: int = QUAD_SEGS) -> float | None:
    """Length (m) of :func:`optimal_path`, or ``None`` if the goal is unreachable."""
    return optimal_path(world, quad_segs=quad_segs).length_m
