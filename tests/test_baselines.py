"""Baseline escapes (random walk, virtual target): they break the collinear deadlock that stalls APF."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ebapf_sim.controllers import ParamError, controller_class, make_controller, make_params
from ebapf_sim.controllers.baselines import RandomWalkParams, VirtualTargetParams
from ebapf_sim.episode import run_episode
from ebapf_sim.grid import OccupancyGrid
from ebapf_sim.types import Observation, TaskInfo
from ebapf_sim.world import load_world
from tests.conftest import WORLDS

BASELINES = ("random_walk", "virtual_target")
SEEDS = range(5)


@pytest.fixture(scope="module")
def collinear():
    return load_world(WORLDS / "paper_collinear.toml")


def test_registered_with_documented_params():
    for name, params in (("random_walk", RandomWalkParams), ("virtual_target", VirtualTargetParams)):
        cls = controller_class(name)
        assert cls.name == name and cls.Params is params
        assert params().max_equilibria == 0  # never give up
        assert params.__doc__ and "Attributes:" in params.__doc__


def test_apf_stalls_on_the_collinear_trap(collinear):
    assert all(run_episode(collinear, "apf", seed=s, compute_optimal=False).outcome == "stalled" for s in SEEDS)


@pytest.mark.slow
@pytest.mark.parametrize("name", BASELINES)
def test_baseline_escapes_the_collinear_trap_in_most_seeds(collinear, name):
    results = [run_episode(collinear, name, seed=s, compute_optimal=False) for s in SEEDS]
    assert sum(r.reached_goal for r in results) >= 4
    assert all(r.equilibria >= 1 for r in results)  # it did meet the deadlock, and got out
    assert sum(r.collisions for r in results) == 0


def test_random_walk_depends_on_the_seed_and_logs_its_walks(collinear):
    a = run_episode(collinear, "random_walk", seed=1, compute_optimal=False)
    b = run_episode(collinear, "random_walk", seed=2, compute_optimal=False)
    assert not np.array_equal(a.trajectory, b.trajectory)
    started = [e for e in a.events if e.kind == "walk_started"]
    ended = [e for e in a.events if e.kind == "walk_ended"]
    assert len(started) == a.equilibria >= 1
    walk_steps = round(RandomWalkParams().walk_s / 0.05)
    assert ended and ended[0].step - started[0].step == walk_steps


def test_virtual_target_events(collinear):
    r = run_episode(collinear, "virtual_target", seed=0, compute_optimal=False)
    kinds = [e.kind for e in r.events]
    assert "target_set" in kinds and ("target_reached" in kinds or "target_timeout" in kinds)
    target = next(e for e in r.events if e.kind == "target_set")
    data = dict(target.data)
    offset = math.dist((data["target_x"], data["target_y"]), target.position)
    assert offset == pytest.approx(VirtualTargetParams().vt_offset_m, abs=1e-9)
    assert abs(data["target_x"] - target.position[0]) < 0.2  # perpendicular to the goal direction (+x)


def _task() -> TaskInfo:
    return TaskInfo(goal=np.array([18.0, 6.0]), goal_tolerance_m=0.3, robot_radius_m=0.25, robot_mass_kg=1.0,
                    max_speed_mps=1.0, max_force_n=10.0, dt_s=0.05, bounds=(0.0, 0.0, 20.0, 12.0))


def _obs(grid: OccupancyGrid, pos=(8.0, 6.0)) -> Observation:
    return Observation(step=0, time_s=0.0, position=np.array(pos), velocity=np.zeros(2), scan=None, grid=grid,
                       new_cells=0)


def test_virtual_target_prefers_the_free_side():
    ctrl = make_controller("virtual_target")
    ctrl.reset(rng=np.random.default_rng(0), task=_task())
    grid = OccupancyGrid((0.0, 0.0, 20.0, 12.0), 0.1)
    grid.mark_points(np.array([[8.0 + dx, 7.2] for dx in np.linspace(-1.0, 1.0, 21)]))  # a wall on the left (+y)
    left, right = ctrl.side_points(np.array([8.0, 6.0]))
    assert left == pytest.approx([8.0, 8.0]) and right == pytest.approx([8.0, 4.0])
    for seed in range(5):
        ctrl.reset(rng=np.random.default_rng(seed), task=_task())
        assert ctrl.choose_target(_obs(grid)) == pytest.approx([8.0, 4.0])


def test_virtual_target_tie_is_a_coin_and_targets_stay_in_bounds():
    ctrl = make_controller("virtual_target", {"vt_offset_m": "10"})
    grid = OccupancyGrid((0.0, 0.0, 20.0, 12.0), 0.1)
    sides = set()
    for seed in range(16):
        ctrl.reset(rng=np.random.default_rng(seed), task=_task())
        t = ctrl.choose_target(_obs(grid))
        assert 0.25 <= t[1] <= 11.75
        sides.add(float(t[1]) > 6.0)
    assert sides == {True, False}


@pytest.mark.parametrize(("name", "key", "value"), [
    ("random_walk", "walk_s", "0"), ("random_walk", "walk_turn_s", "-1"), ("random_walk", "walk_force_n", "nan"),
    ("virtual_target", "vt_offset_m", "0"), ("virtual_target", "vt_timeout_s", "inf"),
    ("virtual_target", "vt_side", "left")])
def test_bad_params_are_rejected(name, key, value):
    with pytest.raises(ParamError, match=key):
        make_params(name, {key: value})

