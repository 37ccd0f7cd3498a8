"""The visibility-graph optimum against analytic shortest paths and the whole graph searched densely."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import shapely
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ebapf_sim.optimal import (
    QUAD_SEGS,
    OptimalPath,
    _build,
    _Graph,
    _TangentIndex,
    inflation_radius,
    optimal_length,
    optimal_path,
    shortest_path,
)
from ebapf_sim.world import WorldError, import_map, world_from_dict
from tests.oracles import dense_shortest_path

R = 0.25
MAZE = Path(__file__).parent / "fixtures" / "maze-32-32-4.map"


def make_world(obstacles=(), start=(1.0, 5.0), goal=(19.0, 5.0), bounds=(0.0, 0.0, 20.0, 10.0)):
    return world_from_dict({
        "name": "t", "bounds": list(bounds), "robot": {"start": list(start), "radius": R},
        "goal": {"position": list(goal)}, "obstacles": list(obstacles)})


def rect(x0, y0, x1, y1):
    return {"polygon": [[x0, y0], [x1, y0], [x1, y1], [x0, y1]]}


def rounded_square_detour(half: float, rad: float, x: float) -> float:
    """Start (-x, 0) to goal (x, 0) around the square [-half, half]^2 grown by ``rad`` (rounded)."""
    d = math.hypot(x - half, half)
    tangent = math.sqrt(d * d - rad * rad)
    turn = math.atan2(half, x - half) + math.asin(rad / d)  # tangent direction to the top edge
    return 2 * (tangent + rad * turn) + 2 * half


def disc_detour(rho: float, x: float) -> float:
    """Start (-x, 0) to goal (x, 0) around the disc of radius ``rho`` at the origin."""
    return 2 * math.sqrt(x * x - rho * rho) + rho * (math.pi - 2 * math.acos(rho / x))


def path_clearance(world, waypoints: np.ndarray) -> float:
    """Smallest distance from the path (polyline) to any true obstacle."""
    line = shapely.LineString(waypoints) if len(waypoints) > 1 else shapely.Point(waypoints[0])
    return min((line.distance(p) for p in world.obstacle_polygons()), default=math.inf)


def test_open_world_is_the_straight_line():
    world = make_world(start=(1.0, 2.0), goal=(18.5, 7.25))
    path = optimal_path(world)
    assert path.length_m == pytest.approx(math.dist((1.0, 2.0), (18.5, 7.25)), abs=1e-9)
    np.testing.assert_array_equal(path.waypoints, [[1.0, 2.0], [18.5, 7.25]])
    assert path.solvable
    assert not path.waypoints.flags.writeable


def test_square_detour_matches_the_rounded_square():
    half, x = 1.0, 9.0
    world = make_world([rect(10 - half, 5 - half, 10 + half, 5 + half)])
    length = optimal_length(world)
    exact = rounded_square_detour(half, R, x)
    upper = rounded_square_detour(half, inflation_radius(R, QUAD_SEGS), x)
    assert exact - 1e-9 <= length <= upper + 1e-9  # circumscribed arcs: never shorter
    assert length == pytest.approx(exact, rel=5e-3)
    assert length > 2 * x + 1e-3


def test_disc_detour_matches_tangent_arc_tangent():
    radius, x = 1.5, 9.0
    world = make_world([{"circle": {"center": [10.0, 5.0], "radius": radius}}])
    path = optimal_path(world)
    assert path.length_m == pytest.approx(disc_detour(radius + R, x), rel=5e-3)
    # the 32-gon lies between its inscribed disc and the circle: bound the result both ways
    inscribed = radius * math.cos(math.pi / 32)
    assert disc_detour(inscribed + R, x) - 1e-9 <= path.length_m
    assert path.length_m <= disc_detour(radius + inflation_radius(R), x) + 1e-9
    assert path_clearance(world, path.waypoints) >= R - 1e-9


def test_gap_narrower_than_the_robot_is_not_used():
    # a wall at x = 10 from y = 1 to y = 9 with a 0.4 m gap (< 2 r = 0.5 m) at y = 5
    wall = [rect(9.8, 1.0, 10.2, 4.8), rect(9.8, 5.2, 10.2, 9.0)]
    length = optimal_length(make_world(wall))
    assert length is not None
    assert length > 2 * math.hypot(9.0, 4.0 + R) - 1e-9  # must go round an end of the wall
    # the same gap is used once it is wide enough
    wide = [rect(9.8, 1.0, 10.2, 4.2), rect(9.8, 5.8, 10.2, 9.0)]
    assert optimal_length(make_world(wide)) == pytest.approx(18.0, abs=1e-9)


def test_wall_across_the_world_with_a_narrow_gap_blocks():
    wall = [rect(9.8, 0.0, 10.2, 4.8), rect(9.8, 5.2, 10.2, 10.0)]
    path = optimal_path(make_world(wall))
    assert path.length_m is None
    assert not path.solvable
    assert path.waypoints.shape == (0, 2)


def test_walled_off_goal_is_unreachable():
    box = [rect(15, 3, 18, 3.3), rect(15, 6.7, 18, 7), rect(15, 3, 15.3, 7), rect(17.7, 3, 18, 7)]
    assert optimal_length(make_world(box, goal=(16.5, 5.0))) is None


def test_border_wall_counts():
    # a block leaving a 0.45 m strip to the top border: the disc cannot pass above it
    world = make_world([rect(9, 0.0, 11, 9.55)], start=(1.0, 9.0), goal=(19.0, 9.0))
    assert optimal_length(world) is None


def test_concave_obstacle_path_is_collision_free():
    u_shape = {"polygon": [[8, 2], [12, 2], [12, 8], [8, 8], [8, 7], [11, 7], [11, 3], [8, 3]]}
    world = make_world([u_shape])
    path = optimal_path(world)
    assert path.length_m > 18.0
    assert path_clearance(world, path.waypoints) >= R - 1e-9
    segs = np.diff(path.waypoints, axis=0)
    assert path.length_m == pytest.approx(float(np.hypot(*segs.T).sum()), abs=1e-9)


def test_endpoint_closer_than_the_inflation_is_still_reachable():
    # start 0.1 mm beyond the robot radius from the block: inside the circumscribed C-obstacle
    start = (9.0 - R - 1e-4, 5.0)
    world = make_world([rect(9, 4, 11, 6)], start=start)
    path = optimal_path(world)
    assert path.length_m is not None
    assert path.length_m > 19.0 - start[0]
    assert path_clearance(world, path.waypoints) >= R - 1e-9
    assert path.length_m == pytest.approx(dense(world), abs=1e-9)  # the loose start joins every corner


def test_memo_returns_the_same_object():
    world = make_world([rect(9, 4, 11, 6)])
    assert optimal_path(world) is optimal_path(world)


def fifty_obstacle_world():
    rng = np.random.default_rng(7)
    obstacles, centres = [], []
    while len(obstacles) < 50:
        c = rng.uniform(2.0, 28.0, 2)
        size = rng.uniform(0.3, 1.0)
        if min(math.dist(c, (1, 1)), math.dist(c, (29, 29))) < 2.5:
            continue
        if any(math.dist(c, q) < size + s + 0.7 for q, s in centres):
            continue
        centres.append((c, size))
        if len(obstacles) % 2:
            obstacles.append({"circle": {"center": c.tolist(), "radius": size}})
        else:
            angles = np.sort(rng.uniform(0, 2 * math.pi, rng.integers(3, 8)))
            obstacles.append({"polygon": (c + size * np.c_[np.cos(angles), np.sin(angles)]).tolist()})
    return make_world(obstacles, start=(1, 1), goal=(29, 29), bounds=(0, 0, 30, 30))


def dense(world, quad_segs=QUAD_SEGS):
    return dense_shortest_path(world.obstacle_polygons(), world.robot.start, world.goal.position,
                               world.robot.radius_m, world.bounds, quad_segs)


@pytest.mark.slow
def test_fifty_obstacles_match_the_whole_graph():
    world = fifty_obstacle_world()
    path = optimal_path(world)
    assert path.length_m == pytest.approx(dense(world), abs=1e-9)
    assert path.length_m > math.dist((1, 1), (29, 29)) + 1e-3  # the diagonal is blocked
    assert path_clearance(world, path.waypoints) >= R - 1e-9
    segs = np.diff(path.waypoints, axis=0)
    assert path.length_m == pytest.approx(float(np.hypot(*segs.T).sum()), abs=1e-9)


def around_corner(s, g, c, rho: float) -> float:
    """Shortest path from ``s`` to ``g`` around the disc (``c``, ``rho``) on the side away from the
    straight line (the line passes the other side of ``c``): tangent, arc, tangent."""
    s, g, c = (np.asarray(p, dtype=float) for p in (s, g, c))
    ds, dg = math.dist(s, c), math.dist(g, c)
    cos = float(np.dot(s - c, g - c)) / (ds * dg)
    side = 2 * math.pi - math.acos(cos)  # the angle at c through the side the path takes
    arc = side - math.acos(rho / ds) - math.acos(rho / dg)
    return math.sqrt(ds * ds - rho * rho) + math.sqrt(dg * dg - rho * rho) + rho * arc


# a walled region (outer square 0..20) whose hole is an L: arms [2, 18] x [2, 8] and [2, 8] x [2, 18]
L_HOLE = [(2, 2), (18, 2), (18, 8), (8, 8), (8, 18), (2, 18)]
WALLS = shapely.Polygon([(0, 0), (20, 0), (20, 20), (0, 20)], [L_HOLE])


def test_robot_in_a_hole_goes_round_its_inner_corner():
    s, g = (15.0, 5.0), (5.0, 15.0)  # the straight line crosses the wall at (10, 10)
    path = shortest_path([WALLS], s, g, R, (0.0, 0.0, 24.0, 20.0))
    exact = around_corner(s, g, (8, 8), R)
    upper = around_corner(s, g, (8, 8), inflation_radius(R))
    assert exact - 1e-9 <= path.length_m <= upper + 1e-9
    assert path.length_m > math.dist(s, g) + 1.0
    assert shapely.LineString(path.waypoints).distance(WALLS) >= R - 1e-9
    # the same free space without a hole: the hole's walls as the border, the wall corner as a block
    block = shapely.box(8, 8, 18, 18)
    assert path.length_m == pytest.approx(shortest_path([block], s, g, R, (2, 2, 18, 18)).length_m, abs=1e-9)
    # and through the world format
    world = world_from_dict({
        "name": "hole", "bounds": [0.0, 0.0, 24.0, 20.0], "robot": {"start": list(s), "radius": R},
        "goal": {"position": list(g)},
        "obstacles": [{"polygon": [[0, 0], [20, 0], [20, 20], [0, 20]], "holes": [[list(p) for p in L_HOLE]]}]})
    assert optimal_length(world) == pytest.approx(path.length_m, abs=1e-12)


def test_a_hole_is_closed_from_outside():
    inside, outside = (5.0, 5.0), (22.0, 10.0)
    assert shortest_path([WALLS], inside, outside, R, (0.0, 0.0, 24.0, 20.0)).length_m is None
    assert shortest_path([WALLS], outside, (23.0, 1.0), R, (0.0, 0.0, 24.0, 20.0)).length_m == pytest.approx(
        math.dist(outside, (23.0, 1.0)))


def test_a_walled_off_goal_is_answered_without_searching_the_start_region():
    # a 60 m x 30 m field of 1 m pillars (thousands of corners), the goal in a walled pocket
    pillars = [shapely.box(x, y, x + 1, y + 1) for x in range(2, 50, 3) for y in range(2, 28, 3)]
    pocket = shapely.box(52, 10, 58, 20).difference(shapely.box(53, 11, 57, 19))
    bounds = (0.0, 0.0, 60.0, 30.0)
    built = _build([*pillars, pocket], (1.0, 1.0), (55.0, 15.0), R, bounds, QUAD_SEGS)
    graph, _, _, separated = built
    assert len(graph.attrs) > 5000
    assert separated()
    assert shortest_path([*pillars, pocket], (1.0, 1.0), (55.0, 15.0), R, bounds).length_m is None
    # a door as wide as the disc (plus 1e-6 m): the region that holds every edge is connected
    tight = pocket.difference(shapely.box(52, 15 - R - 5e-7, 53, 15 + R + 5e-7))
    assert not _build([*pillars, tight], (1.0, 1.0), (55.0, 15.0), R, bounds, QUAD_SEGS)[3]()
    wide = pocket.difference(shapely.box(52, 14, 53, 16))
    assert shortest_path([*pillars, wide], (1.0, 1.0), (55.0, 15.0), R, bounds).length_m is not None


def test_an_end_in_collision_or_out_of_the_box_is_unreachable():
    block = [shapely.box(9, 4, 11, 6)]
    bounds = (0.0, 0.0, 20.0, 10.0)
    assert shortest_path(block, (10.0, 5.0), (18.0, 5.0), R, bounds).length_m is None  # inside the block
    assert shortest_path(block, (9.0 - R + 1e-6, 5.0), (18.0, 5.0), R, bounds).length_m is None  # too close
    assert shortest_path(block, (0.2, 5.0), (18.0, 5.0), R, bounds).length_m is None  # the border is a wall
    assert shortest_path(block, (R, 5.0), (18.0, 5.0), R, bounds).length_m is not None  # touching is fine


def grid_world(rng: np.random.Generator, cols: int, rows: int, blocked: float, radius: float):
    """Blocked 1 m cells merged into polygons (holes where they enclose free cells), two free cell
    centres as ends, or ``None`` if fewer than two cells are free enough."""
    mask = rng.random((rows, cols)) < blocked
    cells = [shapely.box(c, r, c + 1, r + 1) for r, c in zip(*np.nonzero(mask), strict=True)]
    polygons = list(shapely.get_parts(shapely.union_all(cells))) if cells else []
    free = [(c + 0.5, r + 0.5) for r, c in zip(*np.nonzero(~mask), strict=True)]
    union = shapely.union_all(polygons) if polygons else shapely.Point()
    free = [p for p in free if union.distance(shapely.Point(p)) >= radius and radius <= min(p) and
            p[0] <= cols - radius and p[1] <= rows - radius]
    if len(free) < 2:
        return None
    i, j = rng.choice(len(free), 2, replace=False)
    return polygons, free[i], free[j], (0.0, 0.0, float(cols), float(rows))


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from([0.1, 0.25, 0.4]), st.sampled_from([4, 16]))
def test_lazy_search_equals_the_whole_graph_on_grid_maps(seed, radius, quad_segs):
    case = grid_world(np.random.default_rng(seed), 12, 9, 0.3, radius)
    if case is None:
        return
    polygons, start, goal, bounds = case
    path = shortest_path(polygons, start, goal, radius, bounds, quad_segs=quad_segs)
    reference = dense_shortest_path(polygons, start, goal, radius, bounds, quad_segs)
    if reference is None:
        assert path.length_m is None
        return
    built = _build(polygons, start, goal, radius, bounds, quad_segs)
    assert isinstance(built, OptimalPath) or not built[3]()  # a path exists: never "separated"
    assert path.length_m == pytest.approx(reference, abs=1e-9)
    if len(path.waypoints) > 1 and polygons:
        assert shapely.LineString(path.waypoints).distance(shapely.union_all(polygons)) >= radius - 1e-9


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_lazy_search_equals_the_whole_graph_on_a_maze(seed):
    world = import_map(MAZE, pairs=1, seed=seed).worlds[0]
    assert optimal_length(world) == pytest.approx(dense(world), abs=1e-9)


def built_graph(seed: int):
    case = None
    rng = np.random.default_rng(seed)
    while case is None:
        case = grid_world(rng, 40, 30, 0.2, 0.25)
    polygons, _, _, bounds = case
    # ends that cannot see each other: the search's inputs are built
    built = _build(polygons, (0.5, 0.5), (39.5, 29.5), 0.25, bounds, QUAD_SEGS)
    assert not isinstance(built, OptimalPath)
    return polygons, built


@pytest.mark.parametrize("seed", [3, 4])
def test_tangent_index_finds_every_tangent_pair(seed):
    _, (graph, index, _, _) = built_graph(seed)
    n = len(graph.attrs)
    assert n > 1000
    everyone, every = np.ones(n, dtype=bool), np.arange(n)
    near_pairs = 0
    for a in np.random.default_rng(seed).choice(n, 400, replace=False).tolist() + [0, 1]:
        brute = every[graph.joined(a, every) & (every != a)]
        np.testing.assert_array_equal(index.partners(a, everyone), brute)
        near_pairs += int((np.hypot(*(graph.attrs[brute, :2] - graph.attrs[a, :2]).T) < index.near_m).sum())
    assert near_pairs > 0  # pairs closer than rho exist: the k-d tree part is exercised
    some_closed = everyone.copy()
    some_closed[::3] = False
    for a in range(2, 60):
        brute = every[graph.joined(a, every) & (every != a) & some_closed]
        np.testing.assert_array_equal(index.partners(a, some_closed), brute)


def test_tangent_index_finds_pairs_closer_than_its_slack_covers():
    # synthetic corners over 1 km (tolerance -1e-9 * 1000**2: rho = 3.2 m), a third of them within
    # 1 cm of another one, tangent lines at random, turns up to 0.3 rad, three degenerate ones
    rng = np.random.default_rng(11)
    base = rng.uniform(0, 1000, (2000, 2))
    twins = base[rng.integers(len(base), size=1000)] + rng.uniform(-0.01, 0.01, (1000, 2))
    nodes = np.concatenate([[[0.0, 0.0], [1000.0, 1000.0]], base, twins])
    theta, turn = rng.uniform(0, 2 * math.pi, len(nodes)), rng.uniform(0, 0.3, len(nodes))
    v = np.c_[np.cos(theta - turn / 2), np.sin(theta - turn / 2)]
    u = -np.c_[np.cos(theta + turn / 2), np.sin(theta + turn / 2)]
    u[:2] = v[:2] = 0.0
    u[5], v[6], v[7] = 0.0, 0.0, u[7]
    perp = [1.0, -1.0]
    graph = _Graph(attrs=np.column_stack([nodes, u[:, ::-1] * perp, v[:, ::-1] * perp]),
                   loose=np.zeros(len(nodes), dtype=bool), tol=-1e-9 * 1000.0**2, obstacles=None, clear_m=0.0)
    index = _TangentIndex(graph, u, v)
    everyone, every = np.ones(len(nodes), dtype=bool), np.arange(len(nodes))
    close = 0
    for a in [*range(10), *rng.choice(len(nodes), 300, replace=False).tolist()]:
        brute = every[graph.joined(a, every) & (every != a)]
        np.testing.assert_array_equal(index.partners(a, everyone), brute)
        close += int((np.hypot(*(nodes[brute] - nodes[a]).T) < index.near_m).sum())
    assert close > 0


def test_raster_only_certifies_blocked_segments():
    polygons, (graph, _, raster, _) = built_graph(5)
    obstacles = shapely.union_all(polygons)
    rng = np.random.default_rng(5)
    nodes = graph.attrs[:, :2]
    for _ in range(40):
        a = nodes[rng.integers(len(nodes))]
        b = nodes[rng.choice(len(nodes), 200)]
        proven = raster.blocked(a, b)
        truly = shapely.dwithin(obstacles, shapely.linestrings(np.stack([np.broadcast_to(a, b.shape), b], axis=1)),
                                graph.clear_m)
        assert not (proven & ~truly).any()
        assert proven.sum() > 0.5 * truly.sum()  # most long blocked segments cross an obstacle's cells


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(st.lists(st.tuples(st.floats(1.0, 19.0), st.floats(1.0, 9.0), st.floats(0.2, 2.0)), max_size=8))
def test_never_shorter_than_the_straight_line_and_never_collides(discs):
    obstacles = [{"circle": {"center": [x, y], "radius": rad}} for x, y, rad in discs]
    try:
        world = make_world(obstacles)
    except WorldError:  # a disc covers the start or goal, or leaves the bounds
        return
    path = optimal_path(world)
    if path.length_m is None:
        return
    assert path.length_m >= 18.0 - 1e-9
    assert path_clearance(world, path.waypoints) >= R - 1e-9
    xs, ys = path.waypoints.T
    assert xs.min() >= R - 1e-9
    assert xs.max() <= 20 - R + 1e-9
    assert ys.min() >= R - 1e-9
    assert ys.max() <= 10 - R + 1e-9
