"""Shortest collision-free path of the robot's disc on the *true* world: the benchmark's yardstick.

What is computed (an exact visibility graph over configuration-space obstacles):

1. The robot (a disc of radius ``r``) becomes a point by inflating every obstacle polygon by ``r``
   (Minkowski sum with the disc) and shrinking the bounds box by ``r`` (the border is a wall). The
   round joins of the inflation are polygons that *circumscribe* the true arcs: shapely buffers by
   ``d`` with ``q`` segments per quarter circle (quantum ``pi / (2 q)``). GEOS rounds the number of
   segments of a fillet to the nearest integer, so one segment may span up to 1.5 quanta; its chord
   then lies ``d cos(3 pi / (8 q))`` from the corner, hence ``d = r / cos(3 pi / (8 q))``. The
   approximate C-obstacle contains the true one (paths never cut corners) and lies inside the
   inflation by ``d``. Obstacles may have holes: a robot inside a walled region moves in the hole.
2. Nodes are the start, the goal and the boundary vertices of that approximate free region where
   the boundary turns away from free space (convex obstacle corners); reflex corners never lie on
   shortest paths.
3. Two nodes are joined if their segment is locally tangent at both ring vertices (a necessary
   condition for lying on a shortest path, :func:`_tangent`) and *truly* collision-free: its
   distance to the true obstacle polygons is at least ``r - 1e-9`` m (shapely 2 ``dwithin`` on the
   prepared union; every node lies in the convex shrunk bounds box, so the border needs no test).
   The length is that of the shortest start-goal path in this graph.

How it is searched (:func:`shortest_path`; the graph is never built whole): A* from the start with
the straight-line distance to the goal as heuristic, and lazy edges. Expanding a node lists its
tangent partners through an index of tangent directions (:class:`_TangentIndex`: a few hundred
candidates instead of every node), drops the segments a raster of the obstacles proves blocked
(:class:`_BlockedRaster`), and queues the rest unchecked; the exact ``dwithin`` test runs when a
queued edge is popped, so only for edges that could still be on a shortest path. The result is the
shortest path of the whole graph (the tests build that graph, ``O(V^2)`` pairs, for reference).
Cost: a few milliseconds on the shipped worlds, seconds on a 256 m city map (70,000 nodes), where
trying every pair took 1-2 minutes (``tools/bench_optimal.py``).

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
what the simulator collides with.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import shapely
from shapely.geometry import box
from shapely.geometry.polygon import orient

from ebapf_sim.world import WorldSpec

__all__ = ["QUAD_SEGS", "OptimalPath", "free_region", "inflation_radius", "optimal_length", "optimal_path",
           "shortest_path"]

QUAD_SEGS = 16
"""Segments per quarter circle of the inflated corners (default accuracy, see the module doc)."""

_TOL_M = 1e-9  # an edge may come this much closer than the robot radius to an obstacle
_TANGENT_TOL = 1e-9  # tangency products may be this much (times the squared node extent) below zero
_BINS = 256  # line-direction bins of the tangent index over [0, pi)
_SLACK_RAD = 0.01  # each node's interval of tangent directions is widened by this much on both sides
_INDEX_MIN_NODES = 1024  # in smaller graphs every node is tried (as fast as the index there)
_RASTER_CELLS_MAX = 1 << 22  # beyond this many cells there is no raster (the exact test alone decides)
_RASTER_SAMPLES = 16  # raster samples along each tangent partner's segment
_SEPARATION_AFTER = 2000  # expansions short of the goal before start and goal are checked for separation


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
    return _free_space(world.obstacle_polygons(), world.robot.radius_m, world.bounds, quad_segs)


def _free_space(polygons: Sequence[shapely.Geometry], radius_m: float, bounds: Sequence[float],
                quad_segs: int) -> shapely.Geometry:
    xmin, ymin, xmax, ymax = bounds
    border = box(xmin + radius_m, ymin + radius_m, xmax - radius_m, ymax - radius_m)
    if not polygons:
        return border
    cobs = shapely.union_all(shapely.buffer(polygons, inflation_radius(radius_m, quad_segs), quad_segs=quad_segs))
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


def _tangent(dx, dy, ux, uy, vx, vy, tol: float) -> np.ndarray:
    """The tangency rule at one end of segments ``d = (dx, dy)`` (arrays broadcast).

    The line through ring vertex ``a`` along ``d`` must leave both ring neighbours of ``a`` on one
    side: ``cross(d, u) * cross(d, v) >= tol``, where ``(ux, uy)`` and ``(vx, vy)`` are ``perp`` of
    the unit directions to them (``perp(w) = (wy, -wx)``, so ``cross(d, w) = d . perp(w)``). Start
    and goal have ``u = v = 0`` and always pass; ``tol`` (slightly negative) only ever admits more.
    """
    return (dx * ux + dy * uy) * (dx * vx + dy * vy) >= tol


@dataclass(frozen=True, slots=True, eq=False)
class _Graph:
    """Nodes (0 start, 1 goal, then corners), with what the tangency rule and edge test need.

    ``attrs`` rows are ``x, y, perp(u), perp(v)``. ``loose`` marks an endpoint closer than ``d`` to an
    obstacle: it lies inside the approximation, where the rule at the far end does not apply, so it
    may join every corner.
    """

    attrs: np.ndarray
    loose: np.ndarray
    tol: float
    obstacles: shapely.Geometry
    clear_m: float

    @property
    def nodes(self) -> np.ndarray:
        return self.attrs[:, :2]

    def joined(self, a: int, idx: np.ndarray) -> np.ndarray:
        """Which nodes ``idx`` pass the tangency rule with node ``a`` (both ends)."""
        xa, ya, uxa, uya, vxa, vya = self.attrs[a]
        x, y, ux, uy, vx, vy = self.attrs[idx].T
        dx, dy = x - xa, y - ya
        ok = _tangent(dx, dy, uxa, uya, vxa, vya, self.tol) & _tangent(dx, dy, ux, uy, vx, vy, self.tol)
        if a >= 2:
            return ok | self.loose[idx]
        return ok | ((idx >= 2) & self.loose[a])

    def visible(self, i: np.ndarray | int, j: np.ndarray | int) -> np.ndarray:
        """Exact edge test: the segments from node ``i`` to node ``j > i`` keep ``clear_m`` from the
        obstacles (one orientation per pair, whichever search asks)."""
        segments = shapely.linestrings(self.attrs[np.array([i, j]).T, :2])
        return ~shapely.dwithin(self.obstacles, segments, self.clear_m)


def shortest_path(polygons: Iterable[shapely.Geometry], start: Sequence[float], goal: Sequence[float],
                  radius_m: float, bounds: Sequence[float], *, quad_segs: int = QUAD_SEGS) -> OptimalPath:
    """Shortest path of a disc's centre among polygons (holes are free space) inside a walled box.

    Args:
        polygons: Obstacles (shapely polygons, possibly with interiors).
        start: Start ``(x, y)`` of the disc's centre (m).
        goal: Goal of the disc's centre (m).
        radius_m: Radius of the disc (m).
        bounds: ``(xmin, ymin, xmax, ymax)`` of the box (m); its border is a wall.
        quad_segs: Segments per quarter circle of the inflated corners (see the module doc).

    Returns:
        The path; ``length_m`` is ``None`` when the goal cannot be reached, which includes a start or
        goal closer than ``radius_m - 1e-9`` to an obstacle or the border (unless the two coincide).
    """
    built = _build(list(polygons), start, goal, radius_m, bounds, quad_segs)
    return built if isinstance(built, OptimalPath) else _astar(*built)


def _build(polygons: list, start, goal, radius_m: float, bounds, quad_segs: int
           ) -> OptimalPath | tuple[_Graph, _TangentIndex, _BlockedRaster, Callable[[], bool]]:
    """The search's inputs, or the answer when no search is needed (coincident ends, an end out of
    the box, a free straight line)."""
    start_xy, goal_xy = np.asarray(start, dtype=float), np.asarray(goal, dtype=float)
    if np.array_equal(start_xy, goal_xy):
        return _result(0.0, np.stack([start_xy, goal_xy]))
    lower = np.asarray(bounds[:2], dtype=float) + radius_m
    upper = np.asarray(bounds[2:], dtype=float) - radius_m
    ends = np.stack([start_xy, goal_xy])
    if not np.all((lower - _TOL_M <= ends) & (ends <= upper + _TOL_M)):
        return _result(None, np.empty((0, 2)))
    obstacles = shapely.union_all(polygons)
    shapely.prepare(obstacles)
    clear = radius_m - _TOL_M
    if not shapely.dwithin(obstacles, shapely.LineString(ends), clear):
        return _result(math.dist(start_xy, goal_xy), ends)
    region = _free_space(polygons, radius_m, bounds, quad_segs)
    corners, prev, nxt = _corners(region)
    nodes = np.concatenate([ends, corners])
    pad = np.full((2, 2), np.nan)
    u = _unit(np.concatenate([pad, prev]) - nodes)
    v = _unit(np.concatenate([pad, nxt]) - nodes)
    loose = np.zeros(len(nodes), dtype=bool)
    loose[:2] = ~region.covers(shapely.points(ends))
    graph = _Graph(attrs=np.column_stack([nodes, u[:, ::-1] * [1.0, -1.0], v[:, ::-1] * [1.0, -1.0]]),
                   loose=loose, tol=-_TANGENT_TOL * float(np.ptp(nodes, axis=0).max()) ** 2,
                   obstacles=obstacles, clear_m=clear)
    index, raster = _TangentIndex(graph, u, v), _BlockedRaster(obstacles, lower, upper, clear)
    return graph, index, raster, lambda: _separated(polygons, ends, clear, bounds, quad_segs)


def _separated(polygons: list, ends: np.ndarray, clear: float, bounds, quad_segs: int) -> bool:
    """Whether start and goal lie in different parts of a region that holds every edge of the graph.

    Edges keep more than ``clear`` from the obstacles and stay in the box shrunk by ``r - 1e-9``.
    Shapely's buffer puts its vertices on the offset circles (its arcs are inscribed), so the box
    shrunk by ``s = clear - 1e-9`` minus the obstacles buffered by ``s`` contains every edge: a path
    never leaves one of its parts. An end in no part has no edge.
    """
    xmin, ymin, xmax, ymax = bounds
    s = clear - _TOL_M
    region = box(xmin + s, ymin + s, xmax - s, ymax - s)
    if polygons:
        region = region.difference(shapely.union_all(shapely.buffer(polygons, s, quad_segs=quad_segs)))
    parts = shapely.get_parts(region)
    start_in, goal_in = (shapely.covers(parts, shapely.Point(end)) for end in ends)
    return not (start_in & goal_in).any()


class _TangentIndex:
    """Finds the nodes that pass the tangency rule with a given node without trying them all.

    The lines through corner ``a`` that pass the rule form an interval of directions (mod pi) between
    the lines of ``-u`` and ``v``. Widened by ``s = _SLACK_RAD``, it holds every passing pair at
    least ``rho = sqrt(-tol) / sin(s)`` apart (outside it both crosses exceed ``|d| sin s`` with
    opposite signs); closer pairs come from a k-d tree. Each corner is registered in every direction
    bin its widened interval meets, keyed by its offset across the bin's direction: a partner at
    line direction ``phi`` is registered in ``phi``'s bin as ``a`` is, within ``diagonal * sin(bin / 2)``
    of ``a``'s offset there. Start, goal and corners with degenerate or wide intervals (``wild``) are
    candidates of every query and query every node; in a small graph every node is wild.
    """

    def __init__(self, graph: _Graph, u: np.ndarray, v: np.ndarray) -> None:
        self.graph = graph
        nodes = graph.nodes
        bis = v - u  # bisector of -u and v: the centre of the interval
        centre = np.arctan2(bis[:, 1], bis[:, 0]) % math.pi
        half = 0.5 * np.arctan2(np.abs(u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]), -(u * v).sum(axis=1))
        degenerate = (np.hypot(*u.T) == 0) | (np.hypot(*v.T) == 0) | (np.hypot(*bis.T) < 1e-9)
        self.is_wild = degenerate | (half + _SLACK_RAD >= math.pi / 4) | (len(nodes) <= _INDEX_MIN_NODES)
        self.wild = np.flatnonzero(self.is_wild)
        if self.is_wild.all():  # a small graph: no query needs the tree (nor scipy.spatial's import time)
            self.tree = None
        else:
            from scipy.spatial import cKDTree

            self.tree = cKDTree(nodes)
        self.near_m = math.sqrt(-graph.tol) / math.sin(_SLACK_RAD) * (1 + 1e-9) + 1e-12

        width = math.pi / _BINS
        first = np.floor((centre - half - _SLACK_RAD) / width).astype(np.int64)
        counts = np.floor((centre + half + _SLACK_RAD) / width).astype(np.int64) - first + 1
        counts[self.is_wild] = 0
        node = np.repeat(np.arange(len(nodes)), counts)  # one registration per (node, bin), by node
        bins = (first[node] + np.arange(len(node)) - np.repeat(np.cumsum(counts) - counts, counts)) % _BINS
        theta = (bins + 0.5) * width
        rel = nodes[node] - nodes.min(axis=0)
        diag = math.hypot(*np.ptp(nodes, axis=0))
        half_strip = diag * math.sin(width / 2) * (1 + 1e-9) + 1e-6  # + rounding of the keys
        span = 2 * diag + 2 * half_strip + 1.0  # bins far apart in key space: no range spills over
        keys = bins * span + diag + rel[:, 1] * np.cos(theta) - rel[:, 0] * np.sin(theta)
        order = np.argsort(keys, kind="stable")
        self.sorted_keys, self.members = keys[order], node[order]
        self.keys, self.half_strip = keys, half_strip  # by node: a's registrations are reg[a]:reg[a+1]
        self.reg = np.concatenate([[0], np.cumsum(counts)]).tolist()

    def partners(self, a: int, open_: np.ndarray) -> np.ndarray:
        """Open nodes ``b != a`` (ascending) that pass the tangency rule with ``a``."""
        if self.is_wild[a]:
            idx = np.flatnonzero(open_)
        else:
            own = self.keys[self.reg[a]:self.reg[a + 1]]  # a's key in each of its bins: the strips' centres
            lo = np.searchsorted(self.sorted_keys, own - self.half_strip, side="left").tolist()
            hi = np.searchsorted(self.sorted_keys, own + self.half_strip, side="right").tolist()
            near = self.tree.query_ball_point(self.graph.attrs[a, :2], self.near_m)
            idx = np.concatenate([*(self.members[i:j] for i, j in zip(lo, hi, strict=True)),
                                  np.asarray(near, dtype=np.int64), self.wild])
            idx = idx[open_[idx]]
        idx = np.sort(idx[self.graph.joined(a, idx) & (idx != a)])
        return idx[np.concatenate([[True], idx[1:] != idx[:-1]])] if len(idx) else idx


class _BlockedRaster:
    """Square cells of side below ``clear * sqrt(2)`` whose centre lies inside an obstacle.

    A point of a segment in such a cell is closer than ``clear`` to the obstacle, so the segment is
    blocked. It is a certificate only: a segment with no sample in such a cell still needs the exact
    test. One spare cell around the box keeps every sample's cell inside the array.
    """

    def __init__(self, obstacles: shapely.Geometry, lower: np.ndarray, upper: np.ndarray, clear: float) -> None:
        self.cell = clear * math.sqrt(2.0) * (1 - 1e-6)
        self.frac = ((np.arange(_RASTER_SAMPLES) + 0.5) / _RASTER_SAMPLES)[:, None]
        self.inside = None
        if clear <= 0 or np.prod((upper - lower) / self.cell + 3) > _RASTER_CELLS_MAX:
            return
        self.lower = lower - self.cell
        self.nx, ny = (np.floor((upper - self.lower) / self.cell) + 2).astype(np.int64).tolist()
        gx, gy = np.meshgrid(self.lower[0] + (np.arange(self.nx) + 0.5) * self.cell,
                             self.lower[1] + (np.arange(ny) + 0.5) * self.cell)
        self.inside = shapely.contains_xy(obstacles, gx, gy).ravel()  # row-major: y, then x

    def blocked(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Whether each segment from point ``a`` to a row of ``b`` is proven blocked."""
        if self.inside is None:
            return np.zeros(len(b), dtype=bool)
        ij = ((a + (b - a)[:, None, :] * self.frac - self.lower) / self.cell).astype(np.int64)
        return self.inside[ij[..., 1] * self.nx + ij[..., 0]].any(axis=1)


def _astar(graph: _Graph, index: _TangentIndex, raster: _BlockedRaster, separated: Callable[[], bool]
           ) -> OptimalPath:
    """A* from node 0 to node 1; an edge is tested when it is popped (lazy), never when queued.

    An expansion's queued edges wait as one batch sorted by ``f = g + heuristic``; the heap holds
    each batch's next edge only, so edges longer than the optimum allows are never pushed. A search
    still short of the goal after ``_SEPARATION_AFTER`` expansions asks ``separated()`` once, so an
    unreachable goal in a walled-off region does not cost the whole start region.
    """
    nodes = graph.nodes
    to_goal = np.hypot(nodes[:, 0] - nodes[1, 0], nodes[:, 1] - nodes[1, 1])
    open_ = np.ones(len(nodes), dtype=bool)
    parent = np.full(len(nodes), -1, dtype=np.int64)
    batches: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []  # (f, g, node) of each expansion's edges
    heap = [(float(to_goal[0]), 0.0, 0, -1, -1, 0)]  # f, g, node, from, batch, position in the batch
    expanded = 0
    while heap:
        _, g, v, p, b, k = heapq.heappop(heap)
        if b >= 0 and k + 1 < len(batches[b][2]):  # the batch's next edge takes this one's place
            fs, gs, ws = batches[b]
            heapq.heappush(heap, (fs.item(k + 1), gs.item(k + 1), ws.item(k + 1), p, b, k + 1))
        if not open_[v] or (p >= 0 and not graph.visible(min(p, v), max(p, v))):
            continue
        open_[v] = False
        parent[v] = p
        if v == 1:
            return _result(g, nodes[_trace(parent)])
        expanded += 1
        if expanded == _SEPARATION_AFTER and separated():
            break
        nb = index.partners(v, open_)
        nb = nb[~raster.blocked(nodes[v], nodes[nb])]
        if not len(nb):
            continue
        cost = g + np.maximum(np.hypot(*(nodes[nb] - nodes[v]).T), 1e-12)
        f = cost + to_goal[nb]
        order = np.argsort(f, kind="stable")
        batches.append((f[order], cost[order], nb[order]))
        heapq.heappush(heap, (f.item(order[0]), cost.item(order[0]), nb.item(order[0]), v, len(batches) - 1, 0))
    return _result(None, np.empty((0, 2)))


def _trace(parent: np.ndarray) -> list[int]:
    """Node indices from 0 to 1 along the ``parent`` links (negative at the root)."""
    path = [1]
    while path[-1] != 0:
        path.append(int(parent[path[-1]]))
    return path[::-1]


def _result(length: float | None, waypoints: np.ndarray) -> OptimalPath:
    waypoints = np.array(waypoints, dtype=float)
    waypoints.flags.writeable = False
    return OptimalPath(length_m=length, waypoints=waypoints)


def _solve(world: WorldSpec, quad_segs: int) -> OptimalPath:
    return shortest_path(world.obstacle_polygons(), world.robot.start, world.goal.position, world.robot.radius_m,
                         world.bounds, quad_segs=quad_segs)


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
