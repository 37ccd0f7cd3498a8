"""Procedural worlds: valid, solvable, fair and reproducible."""

from __future__ import annotations

import dataclasses
import tomllib

import numpy as np
import pytest
import shapely

from ebapf_sim.optimal import optimal_length, optimal_path
from ebapf_sim.world import SensorSpec, load_world, world_from_dict
from ebapf_sim.worldgen import KINDS, MIN_CLEARANCE_M, MIN_PASSAGE_M, generate_world

SEEDS = (0, 1, 7)
CASES = [(kind, seed) for kind in KINDS for seed in SEEDS]


@pytest.fixture(scope="module", params=CASES, ids=[f"{k}-{s}" for k, s in CASES])
def case(request):
    kind, seed = request.param
    return kind, seed, generate_world(kind, seed)


def test_named_sized_and_equipped(case):
    kind, seed, world = case
    assert world.name == f"gen-{kind}-{seed}"
    assert world.bounds == (0.0, 0.0, 20.0, 20.0)
    assert world.robot.radius_m == 0.25
    assert world.sensor == SensorSpec()
    assert world.description


def test_round_trips_through_toml(case, tmp_path):
    _, _, world = case
    text = world.to_toml()
    assert world_from_dict(tomllib.loads(text)) == world
    path = tmp_path / "w.toml"
    path.write_text(text)
    assert dataclasses.replace(load_world(path), source=world.source) == world


def test_solvable_with_clearance(case):
    _, _, world = case
    assert world.clearance(world.robot.start) >= MIN_CLEARANCE_M
    assert world.clearance(world.goal.position) >= MIN_CLEARANCE_M
    path = optimal_path(world)
    assert path.length_m is not None
    assert path.length_m >= np.hypot(*np.subtract(world.goal.position, world.robot.start)) - 1e-9
    walls = shapely.union_all(world.obstacle_polygons())
    assert shapely.LineString(path.waypoints).distance(walls) >= world.robot.radius_m - 1e-9


def test_fair_passages(case):
    # a robot just narrower than the minimum passage still gets through
    _, _, world = case
    fat = dataclasses.replace(world, robot=dataclasses.replace(world.robot, radius_m=0.49 * MIN_PASSAGE_M))
    assert optimal_length(fat) is not None


@pytest.mark.parametrize("kind", KINDS)
def test_deterministic(kind):
    before = np.random.get_state()[1].copy()  # noqa: NPY002 (the legacy global state must stay untouched)
    a, b, c = generate_world(kind, 3), generate_world(kind, 3), generate_world(kind, 4)
    assert a == b
    assert a.obstacles != c.obstacles
    np.testing.assert_array_equal(np.random.get_state()[1], before)  # noqa: NPY002


@pytest.mark.parametrize("seed", SEEDS)
def test_u_trap_is_one_concave_octagon_facing_the_start(seed):
    world = generate_world("u-trap", seed)
    trap = world.obstacle_polygons()[0]
    assert len(world.obstacles[0].vertices) == 8
    assert trap.area < 0.8 * trap.convex_hull.area
    # the pocket (hull minus polygon) opens towards the start: its centre is nearer the start
    pocket = trap.convex_hull.difference(trap)
    start, goal = shapely.Point(world.robot.start), shapely.Point(world.goal.position)
    assert pocket.centroid.distance(start) < trap.centroid.distance(start)
    assert trap.centroid.distance(goal) < pocket.centroid.distance(goal)
    # and the straight line to the goal runs into it
    assert shapely.LineString([world.robot.start, world.goal.position]).intersects(trap)


@pytest.mark.parametrize("seed", SEEDS)
def test_clutter_counts(seed):
    world = generate_world("clutter", seed)
    assert 15 <= len(world.obstacles) <= 35
    polys = world.obstacle_polygons()
    assert all(p.area >= p.convex_hull.area - 1e-6 for p in polys)  # convex (up to mm rounding)
    gaps = [a.distance(b) for i, a in enumerate(polys) for b in polys[i + 1:]]
    assert min(gaps) >= MIN_PASSAGE_M - 1e-6


@pytest.mark.parametrize("seed", SEEDS)
def test_corridor_goal_is_far_along_the_corridor(seed):
    world = generate_world("corridor", seed)
    straight = np.hypot(*np.subtract(world.goal.position, world.robot.start))
    assert optimal_length(world) > straight + 1.0


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("size", [10.0, 32.0])
def test_other_sizes(kind, size):
    world = generate_world(kind, 2, size_m=size)
    assert world.bounds == (0.0, 0.0, size, size)
    assert optimal_length(world) is not None


def test_bad_arguments():
    with pytest.raises(ValueError, match="unknown world kind"):
        generate_world("spiral", 0)
    with pytest.raises(ValueError, match="size_m"):
        generate_world("maze", 0, size_m=3.0)
