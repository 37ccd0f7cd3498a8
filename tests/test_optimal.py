"""The visibility-graph optimum against analytic shortest paths."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
import shapely
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ebapf_sim.optimal import QUAD_SEGS, inflation_radius, optimal_length, optimal_path
from ebapf_sim.world import WorldError, world_from_dict

R = 0.25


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


def test_memo_returns_the_same_object():
    world = make_world([rect(9, 4, 11, 6)])
    assert optimal_path(world) is optimal_path(world)


def test_fifty_obstacles_are_fast():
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
    world = make_world(obstacles, start=(1, 1), goal=(29, 29), bounds=(0, 0, 30, 30))
    t0 = time.perf_counter()
    path = optimal_path(world)
    assert time.perf_counter() - t0 < 4.0  # ~0.3 s on an idle core; generous for loaded CI
    assert path.length_m >= math.dist((1, 1), (29, 29))
    assert path_clearance(world, path.waypoints) >= R - 1e-9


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
