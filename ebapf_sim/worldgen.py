"""Procedural worlds: valid by construction, always solvable, reproducible from ``(kind, seed, size)``.

Kinds (:data:`KINDS`):

``clutter``
    15-35 random convex polygons (some elongated) and discs (counts scale with the area away from
    20 m) scattered between a start and a goal on opposite sides of the square.
``u-trap``
    One concave U-shaped polygon (8 vertices) between start and goal, its mouth towards the start
    (the classic APF local minimum), jittered in depth, width, wall thickness and orientation, plus
    a little clutter that keeps clear of the trap.
``corridor``
    A winding corridor (a randomised depth-first-search path across a coarse lattice, plus up to two
    dead-end spurs) carved out of solid wall polygons; the goal is at the far end.
``maze``
    A perfect maze (randomised depth-first search on 4x4 to 6x6 cells, a few extra openings) with
    thin rectangular walls; start and goal in opposite corner cells, the solution at least 15 %
    longer than the straight line.

Fairness: every gap the robot may need is at least :data:`MIN_PASSAGE_M` wide (obstacles are
spaced apart by construction) and every accepted world is checked solvable both for the real robot
and for a fat robot of diameter ``0.9 * MIN_PASSAGE_M``. Start and goal have at least
:data:`MIN_CLEARANCE_M` of clearance. All randomness comes from one ``numpy.random.default_rng(seed)``;
an invalid or unsolvable draw is redrawn from the same generator (at most :data:`MAX_ATTEMPTS`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import numpy as np
import shapely
from shapely.geometry import LineString, MultiPoint, Point, Polygon, box

from ebapf_sim.optimal import optimal_length
from ebapf_sim.world import WorldError, WorldSpec, world_from_dict

__all__ = ["KINDS", "MAX_ATTEMPTS", "MIN_CLEARANCE_M", "MIN_PASSAGE_M", "ROBOT_RADIUS_M", "generate_world"]

KINDS = ("clutter", "u-trap", "corridor", "maze")
ROBOT_RADIUS_M = 0.25
MIN_PASSAGE_M = 1.2
"""No gap between obstacles (or an obstacle and the border) the robot can use is narrower than this."""
MIN_CLEARANCE_M = 0.5
"""Free distance around the robot disc at start and goal (``WorldSpec.clearance``)."""
MAX_ATTEMPTS = 50
MIN_SIZE_M = 8.0

_MIN_DETOUR = {"maze": 1.15}  # a maze whose solution is nearly the straight line is no maze
_ENDPOINT_KEEPOUT_M = ROBOT_RADIUS_M + MIN_CLEARANCE_M + 0.25  # obstacle distance from start/goal
_DECIMALS = 3  # coordinates are rounded to the millimetre: short, exact TOML

Obstacles = list[dict]
Draw = tuple[str, tuple[float, float], tuple[float, float], Obstacles]


def generate_world(kind: str, seed: int, *, size_m: float = 20.0) -> WorldSpec:
    """Draw a procedural world.

    Args:
        kind: One of :data:`KINDS`.
        seed: Seed of the world's ``numpy.random.default_rng`` (a non-negative integer).
        size_m: Side of the square bounds ``(0, 0, size_m, size_m)``; at least 8 m.

    Returns:
        A validated, solvable world named ``gen-{kind}-{seed}``; equal arguments give equal worlds.

    Raises:
        ValueError: Unknown ``kind`` or ``size_m`` too small.
        RuntimeError: No valid, solvable world within :data:`MAX_ATTEMPTS` draws.
    """
    if kind not in KINDS:
        raise ValueError(f"unknown world kind {kind!r}; expected one of {', '.join(KINDS)}")
    if not size_m >= MIN_SIZE_M:
        raise ValueError(f"size_m must be >= {MIN_SIZE_M:g}, got {size_m}")
    rng = np.random.default_rng(seed)
    draw = _DRAWS[kind]
    for _ in range(MAX_ATTEMPTS):
        world = _accept(draw(rng, float(size_m)), f"gen-{kind}-{seed}", float(size_m), _MIN_DETOUR.get(kind, 1.0))
        if world is not None:
            return world
    raise RuntimeError(f"no valid solvable {kind} world for seed {seed} in {MAX_ATTEMPTS} attempts")


def _accept(draw: Draw | None, name: str, size: float, min_detour: float) -> WorldSpec | None:
    """Build and validate a draw; ``None`` if invalid, cramped, unsolvable or too direct.

    ``min_detour`` is the least ratio of the optimal path length to the straight start-goal distance.
    """
    if draw is None:
        return None
    description, start, goal, obstacles = draw
    data = {"name": name, "description": f"{description}; {size:g} m square", "bounds": [0.0, 0.0, size, size],
            "robot": {"start": _round(start), "radius": ROBOT_RADIUS_M},
            "goal": {"position": _round(goal)}, "obstacles": obstacles}
    try:
        world = world_from_dict(data)
    except WorldError:
        return None
    if min(world.clearance(world.robot.start), world.clearance(world.goal.position)) < MIN_CLEARANCE_M:
        return None
    # safety net for the spacing rules: a robot nearly as wide as a minimum passage gets through
    # (coarse arcs suffice: inflated by 0.54 / cos(3 pi / 32) = 0.564 m, still < MIN_PASSAGE_M / 2)
    fat = dataclasses.replace(world, robot=dataclasses.replace(world.robot, radius_m=0.45 * MIN_PASSAGE_M))
    if optimal_length(fat, quad_segs=4) is None:
        return None
    length = optimal_length(world)
    if length is None or length < min_detour * float(np.hypot(*np.subtract(goal, start))):
        return None
    return world


# --- shared helpers ---------------------------------------------------------------------------------


def _round(point) -> list[float]:
    return [round(float(v), _DECIMALS) for v in point]


def _polygon_dict(poly: Polygon) -> dict:
    return {"polygon": [_round(p) for p in np.asarray(poly.exterior.coords)[:-1]]}


def _ends(rng: np.random.Generator, size: float) -> tuple[np.ndarray, np.ndarray]:
    """Start and goal on opposite sides of the centre, in a random direction."""
    phi = rng.uniform(0.0, 2.0 * math.pi)
    half = 0.4 * size * np.array([math.cos(phi), math.sin(phi)])
    centre = np.full(2, size / 2) + rng.uniform(-0.05, 0.05, 2) * size
    lo, hi = 1.5, size - 1.5
    return np.clip(centre - half, lo, hi), np.clip(centre + half, lo, hi)


def _blob(rng: np.random.Generator, centre: np.ndarray, size: float) -> tuple[dict, Polygon]:
    """A disc or a random convex polygon (possibly elongated) of circumradius about ``size``."""
    if rng.random() < 0.35:
        obstacle = {"circle": {"center": _round(centre), "radius": round(size, _DECIMALS)}}
        return obstacle, Point(obstacle["circle"]["center"]).buffer(obstacle["circle"]["radius"], quad_segs=32)
    k = int(rng.integers(3, 8))
    angles = (np.arange(k) + rng.uniform(-0.3, 0.3, k)) * (2 * math.pi / k) + rng.uniform(0, 2 * math.pi)
    points = np.c_[np.cos(angles), np.sin(angles)] * rng.uniform(0.7, 1.0, (k, 1))
    points[:, 0] *= rng.uniform(1.0, 2.5)  # elongate, then rotate
    turn = rng.uniform(0, math.pi)
    rot = np.array([[math.cos(turn), -math.sin(turn)], [math.sin(turn), math.cos(turn)]])
    poly = MultiPoint(centre + size * points @ rot.T).convex_hull
    obstacle = _polygon_dict(poly)
    return obstacle, Polygon(obstacle["polygon"])


def _scatter(rng: np.random.Generator, size: float, count: int, avoid: list[tuple[shapely.Geometry, float]],
             size_range: tuple[float, float], *, exact: bool = True) -> Obstacles | None:
    """Place ``count`` blobs at least :data:`MIN_PASSAGE_M` from each other and from the border.

    Each ``(geometry, distance)`` in ``avoid`` keeps the blobs that far away from it. If the square
    is too full, returns ``None`` (``exact``) or the blobs that did fit.
    """
    inner = box(MIN_PASSAGE_M, MIN_PASSAGE_M, size - MIN_PASSAGE_M, size - MIN_PASSAGE_M)
    avoid, out = list(avoid), []
    for _ in range(40 * count):
        if len(out) == count:
            return out
        obstacle, geom = _blob(rng, rng.uniform(0, size, 2), rng.uniform(*size_range))
        if inner.contains(geom) and all(geom.distance(g) >= gap for g, gap in avoid):
            avoid.append((geom, MIN_PASSAGE_M))
            out.append(obstacle)
    return out if len(out) == count or not exact else None


def _endpoints_avoid(start: np.ndarray, goal: np.ndarray) -> list[tuple[shapely.Geometry, float]]:
    return [(Point(start), _ENDPOINT_KEEPOUT_M), (Point(goal), _ENDPOINT_KEEPOUT_M)]


def _cell_centre(cell: tuple[int, int], side: float) -> tuple[float, float]:
    return (cell[0] + 0.5) * side, (cell[1] + 0.5) * side


def _neighbours(cell: tuple[int, int], n: int) -> list[tuple[int, int]]:
    x, y = cell
    steps = ((x + 1, y), (x - 1, y), (x, y + 1), (x, y - 1))
    return [c for c in steps if 0 <= c[0] < n and 0 <= c[1] < n]


# --- kinds ----------------------------------------------------------------------------------------


def _clutter(rng: np.random.Generator, size: float) -> Draw | None:
    start, goal = _ends(rng, size)
    count = max(3, round(int(rng.integers(15, 36)) * (size / 20.0) ** 2))
    obstacles = _scatter(rng, size, count, _endpoints_avoid(start, goal), (0.3, 1.1))
    if obstacles is None:
        return None
    return f"procedural clutter: {len(obstacles)} convex obstacles", tuple(start), tuple(goal), obstacles


def _u_shape(depth: float, width: float, wall: float) -> np.ndarray:
    """Eight CCW vertices of a U with its mouth at x = 0 facing -x and its back wall at x = depth."""
    h = width / 2
    return np.array([[0, -h], [depth, -h], [depth, h], [0, h], [0, h - wall],
                     [depth - wall, h - wall], [depth - wall, -h + wall], [0, -h + wall]])


def _u_trap(rng: np.random.Generator, size: float) -> Draw | None:
    start, goal = _ends(rng, size)
    axis = (goal - start) / np.linalg.norm(goal - start)
    scale = size / 20.0
    small = min(1.0, scale)
    depth = rng.uniform(2.5, 4.5) * scale
    wall = rng.uniform(0.3, 0.6)
    inner = rng.uniform(2.0, 2.0 + 2.0 * small) * max(1.0, scale)
    turn = math.atan2(axis[1], axis[0]) + math.radians(rng.uniform(-20, 20))
    rot = np.array([[math.cos(turn), -math.sin(turn)], [math.sin(turn), math.cos(turn)]])
    # the straight line start -> goal runs into the U's pocket, slightly off-centre
    pocket = start + rng.uniform(0.5, 0.62) * (goal - start)
    lateral = np.array([-axis[1], axis[0]]) * rng.uniform(-0.25, 0.25) * inner
    local = _u_shape(depth, inner + 2 * wall, wall) - [depth / 2, 0.0]
    u = Polygon(pocket + lateral + local @ rot.T)
    if (u.distance(Point(goal)) < max(1.0, 1.5 * small) or u.distance(Point(start)) < max(1.0, 2.5 * small)
            or not box(MIN_PASSAGE_M, MIN_PASSAGE_M, size - MIN_PASSAGE_M, size - MIN_PASSAGE_M).contains(u)):
        return None
    trap = _polygon_dict(u)
    count = max(1, round(int(rng.integers(5, 13)) * scale**2))  # as many as fit
    avoid = [(Polygon(trap["polygon"]).convex_hull, MIN_PASSAGE_M), *_endpoints_avoid(start, goal)]
    clutter = _scatter(rng, size, count, avoid, (0.3, 0.9), exact=False)
    description = (f"procedural U-trap (depth {depth:.2f} m, mouth {inner:.2f} m) facing the start, "
                   f"plus {len(clutter)} clutter obstacles")
    return description, tuple(start), tuple(goal), [trap, *clutter]


def _lattice_walk(rng: np.random.Generator, n: int, start: tuple[int, int], goal: tuple[int, int]):
    """The randomised depth-first-search tree path ``start -> goal`` on an ``n x n`` lattice."""
    path, seen = [start], {start}
    while path:
        if path[-1] == goal:
            return path
        options = [c for c in _neighbours(path[-1], n) if c not in seen]
        if not options:
            path.pop()
            continue
        cell = options[int(rng.integers(len(options)))]
        seen.add(cell)
        path.append(cell)
    return None


def _corridor(rng: np.random.Generator, size: float) -> Draw | None:
    n = max(3, round(size / 4.0))
    cell = size / n
    width = rng.uniform(1.6, min(2.4, cell - 0.8))  # walls between parallel runs >= 0.8 m
    a, b = (0, int(rng.integers(n))), (n - 1, int(rng.integers(n)))
    if rng.random() < 0.5:  # run along y instead of x
        a, b = a[::-1], b[::-1]
    walk = _lattice_walk(rng, n, a, b)
    if walk is None or len(walk) < n + 2:
        return None
    lines = [LineString([_cell_centre(c, cell) for c in walk])]
    used = set(walk)
    for _ in range(int(rng.integers(0, 3))):  # dead-end spurs off the corridor
        base = walk[int(rng.integers(1, len(walk) - 1))]
        side = [c for c in _neighbours(base, n) if c not in used]
        if side:
            tip = side[int(rng.integers(len(side)))]
            used.add(tip)
            lines.append(LineString([_cell_centre(base, cell), _cell_centre(tip, cell)]))
    hollow = shapely.union_all([ln.buffer(width / 2, cap_style="square", join_style="mitre") for ln in lines])
    obstacles = []
    for i in range(n):
        for j in range(n):
            solid = box(i * cell, j * cell, (i + 1) * cell, (j + 1) * cell).difference(hollow)
            obstacles += [_polygon_dict(p) for p in shapely.get_parts(solid) if p.area > 1e-3]
    description = f"procedural winding corridor ({width:.2f} m wide, {len(walk)} cells, {len(lines) - 1} dead ends)"
    return description, _cell_centre(walk[0], cell), _cell_centre(walk[-1], cell), obstacles


def _maze(rng: np.random.Generator, size: float) -> Draw | None:
    wall = 0.2
    n = int(rng.integers(4, min(6, int(size // (3 * 2 * ROBOT_RADIUS_M + wall))) + 1))
    cell = size / n
    # a wall (a, b) with a < b separates adjacent cells; start from every wall closed
    walls = {((i, j), (i + 1, j)) for i in range(n - 1) for j in range(n)}
    walls |= {((i, j), (i, j + 1)) for i in range(n) for j in range(n - 1)}
    first = (int(rng.integers(n)), int(rng.integers(n)))
    stack, seen = [first], {first}
    while stack:
        here = stack[-1]
        nxt = [c for c in _neighbours(here, n) if c not in seen]
        if not nxt:
            stack.pop()
            continue
        c = nxt[int(rng.integers(len(nxt)))]
        walls.discard((min(here, c), max(here, c)))
        seen.add(c)
        stack.append(c)
    closed = sorted(walls)
    for k in rng.permutation(len(closed))[: int(rng.integers(0, n // 2 + 1))]:  # a few loops
        walls.discard(closed[k])
    obstacles = [_polygon_dict(r) for r in _wall_runs(walls, n, cell, wall, size)]
    corner = int(rng.integers(4))
    s = ((corner & 1) * (n - 1), (corner >> 1) * (n - 1))
    g = (n - 1 - s[0], n - 1 - s[1])
    description = f"procedural {n}x{n} maze ({cell - wall:.2f} m passages)"
    return description, _cell_centre(s, cell), _cell_centre(g, cell), obstacles


def _wall_runs(walls: set, n: int, cell: float, wall: float, size: float) -> list[Polygon]:
    """Merge closed cell walls lying on one grid line into thin rectangles."""
    rects = []
    for vertical in (True, False):
        for line in range(1, n):
            run: list[int] = []
            for k in range(n + 1):
                a, b = ((line - 1, k), (line, k)) if vertical else ((k, line - 1), (k, line))
                if k < n and (a, b) in walls:
                    run.append(k)
                    continue
                if run:
                    lo, hi = max(0.0, run[0] * cell - wall / 2), min(size, (run[-1] + 1) * cell + wall / 2)
                    c0, c1 = line * cell - wall / 2, line * cell + wall / 2
                    rects.append(box(c0, lo, c1, hi) if vertical else box(lo, c0, hi, c1))
                    run = []
    return rects


_DRAWS: dict[str, Callable[[np.random.Generator, float], Draw | None]] = {
    "clutter": _clutter, "u-trap": _u_trap, "corridor": _corridor, "maze": _maze}
