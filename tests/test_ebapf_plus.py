"""ebapf_plus: the navigation function's maths, escapes, a 1 m door with no contact, determinism, the trace."""

import math
from types import SimpleNamespace

import numpy as np
import pytest

from ebapf_sim.controllers import ParamError, make_controller, make_params
from ebapf_sim.controllers.ebapf_plus import EbapfPlusParams
from ebapf_sim.controllers.ebapf_plus.controller import stopping_distance
from ebapf_sim.controllers.ebapf_plus.navigation import NavigationFunction
from ebapf_sim.episode import run_episode
from ebapf_sim.field import IMAGE_SIDE
from ebapf_sim.grid import OccupancyGrid
from ebapf_sim.planning import (
    Heuristic,
    PlanGrid,
    bilinear,
    soften_blocked,
    window_distances,
)
from ebapf_sim.types import NullRecorder
from ebapf_sim.world import world_from_dict


def door_world(door_m: float = 1.0) -> object:
    """Two 8 x 6 m rooms side by side; the wall between them (x in [8, 8.2]) has one door of ``door_m``
    at y in [1, 1 + door_m]; start and goal face each other across the wall, far from the door."""
    y0, y1 = 1.0, 1.0 + door_m
    return world_from_dict({
        "name": "door", "bounds": [0.0, 0.0, 16.2, 6.0],
        "robot": {"start": [4.0, 4.5]}, "goal": {"position": [12.0, 4.5]},
        "obstacles": [{"polygon": [[8.0, 0.0], [8.2, 0.0], [8.2, y0], [8.0, y0]]},
                      {"polygon": [[8.0, y1], [8.2, y1], [8.2, 6.0], [8.0, 6.0]]}],
    })


# -- the planning maths -----------------------------------------------------------------------------------------

def test_window_distances_are_octile_on_a_free_grid():
    cost = np.ones((7, 9))
    d, path = window_distances(cost, 0.5, np.array([0]), np.array([0.0]), start=6 * 9 + 8)
    j, i = np.mgrid[0:7, 0:9]
    octile = 0.5 * (np.maximum(i, j) + (math.sqrt(2) - 1) * np.minimum(i, j))
    assert np.allclose(d, octile, atol=1e-9)
    assert path[0] == 6 * 9 + 8 and path[-1] == 0
    assert len(path) == 9  # 6 diagonal steps and 2 straight ones, endpoints included


def test_sources_start_at_their_values_and_costs_weight_edges():
    cost = np.ones((1, 5))
    cost[0, 2] = 3.0  # entering and leaving cell 2 costs (1 + 3) / 2 per cell
    d, _ = window_distances(cost, 1.0, np.array([0, 4]), np.array([10.0, 0.5]), start=0)
    assert d[0, 4] == pytest.approx(0.5)
    assert d[0, 3] == pytest.approx(1.5)
    assert d[0, 2] == pytest.approx(3.5)
    assert d[0, 1] == pytest.approx(5.5)
    assert d[0, 0] == pytest.approx(min(10.0, 6.5))


def test_heuristic_is_straight_line_until_learned_and_only_rises():
    g = PlanGrid.over((0.0, 0.0, 4.0, 4.0), 1.0)
    h = Heuristic(g, (0.5, 0.5))
    assert h.values(0, 4, 0, 4)[3, 3] == pytest.approx(math.hypot(3, 3))
    h.learn(3, 3, np.array([[10.0]]))
    h.learn(3, 3, np.array([[7.0]]))
    assert h.values(3, 4, 3, 4)[0, 0] == pytest.approx(10.0)
    assert h.values(0, 1, 0, 1)[0, 0] == pytest.approx(0.0)


def test_bilinear_is_exact_on_a_plane():
    jj, ii = np.mgrid[0:4, 0:5]
    plane = 2.0 * ii - 3.0 * jj + 1.0
    val, du, dv = bilinear(plane, 2.3, 1.6)
    assert (val, du, dv) == pytest.approx((2.0 * 2.3 - 3.0 * 1.6 + 1.0, 2.0, -3.0))


def test_soften_blocked_caps_the_jump_at_a_wall():
    d = np.array([[1.0, 2.0, 500.0]])
    out = soften_blocked(d, np.array([[False, False, True]]), 0.3)
    assert out[0].tolist() == pytest.approx([1.0, 2.0, 2.3])


def test_navigation_goes_round_a_known_wall():
    bounds = (0.0, 0.0, 10.0, 10.0)
    grid = OccupancyGrid(bounds, 0.1)
    goal = np.array([8.0, 5.0])
    nav = NavigationFunction(bounds=bounds, goal=goal, robot_radius_m=0.25, map_cell_m=0.1, sensor_range_m=3.0)
    nav.replan(2.0, 5.0, grid)
    d, gx, gy = nav.sample(2.0, 5.0)
    assert d == pytest.approx(6.0, rel=0.03)  # nothing known: the straight line (octile metric, at most +8 %)
    assert gx < 0 and abs(gy) < 0.5 * abs(gx)  # -grad D points at the goal
    grid.mark_points(np.column_stack([np.full(41, 5.05), np.linspace(3.0, 7.0, 41)]))  # a wall x=5, y in [3, 7]
    assert nav.stale(2.0, 5.0, grid, grid.n_occupied) == "new obstacles on the path"
    nav.replan(2.0, 5.0, grid)
    d2, _, _ = nav.sample(2.0, 5.0)
    detour = 2 * math.hypot(3.0, 2.3)  # round an end of the wall, clear of it
    assert detour - 0.3 < d2 < detour + 1.5
    assert np.min(np.abs(nav.path[:, 1] - 5.0)[np.abs(nav.path[:, 0] - 5.05) < 0.2]) > 2.0 + 0.25


# -- outcomes ---------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("stem", ["u_trap", "u_trap_deep", "staggered_walls"])
def test_escapes_traps_larger_than_R_with_no_contact(world_of, stem):
    world = world_of(stem)
    plus = run_episode(world, "ebapf_plus", seed=0)
    assert plus.reached_goal, plus.outcome
    assert plus.collisions == 0
    base = run_episode(world, "ebapf", seed=0, max_steps=plus.steps + 500)
    assert not base.reached_goal


def test_a_one_metre_door_is_passable_with_no_contact():
    world = door_world(1.0)
    plus = run_episode(world, "ebapf_plus", seed=0, max_steps=3000)
    assert plus.reached_goal, plus.outcome
    assert plus.collisions == 0 and plus.min_clearance_m > 0.05
    through = plus.trajectory[np.abs(plus.trajectory[:, 0] - 8.1) < 0.05]
    assert through.shape[0] and np.all((through[:, 1] > 1.25) & (through[:, 1] < 1.75))  # through the door
    paper = run_episode(world, "ebapf", seed=0, max_steps=3000)  # rho0 = 1 m: the door is a ridge of its field
    assert not paper.reached_goal


def test_a_door_narrower_than_the_robot_is_not_forced():
    plus = run_episode(door_world(0.45), "ebapf_plus", seed=0, max_steps=1500)
    assert not plus.reached_goal and plus.collisions == 0


def test_deterministic_per_seed(world_of):
    world = world_of("u_trap")
    a = run_episode(world, "ebapf_plus", seed=3)
    b = run_episode(world, "ebapf_plus", seed=3)
    assert a.steps == b.steps and np.array_equal(a.trajectory, b.trajectory)
    assert [e.as_dict() for e in a.events] == [e.as_dict() for e in b.events]


# -- parameters, trace, image -----------------------------------------------------------------------------------

def test_defaults_and_validation(world_of):
    p = make_params("ebapf_plus")
    assert isinstance(p, EbapfPlusParams) and p.max_equilibria == 0
    assert make_params("ebapf_plus", {"sigma_deg": "10"}).sigma_deg == 10.0
    for kw in ({"sigma_deg": "-1"}, {"q_n": "nan"}, {"q_n": "0"}, {"vanish": "never"}, {"max_equilibria": "-1"},
               {"rho0_m": "1"}, {"rho0": "1"}, {"kr": "1"}, {"follow_vortex": "2"}):
        with pytest.raises(ParamError):
            make_params("ebapf_plus", kw)
    with pytest.raises(ValueError, match="rho_min_m"):  # the repulsion's range is twice the stopping distance
        run_episode(world_of("u_trap"), "ebapf_plus", params={"rho_min_m": 0.2}, max_steps=5)
    task = SimpleNamespace(dt_s=0.05, robot_mass_kg=1.0, max_force_n=10.0)
    assert stopping_distance(0.8, task) == pytest.approx(0.8 * 0.05 + 0.64 / 20.0)


class _Capture(NullRecorder):
    def __init__(self, ctrl, at_step):
        self.ctrl, self.at_step = ctrl, at_step
        self.traces, self.image, self.pos = [], None, None

    def wants_field(self, step, grid_changed, sources_changed):
        return step == self.at_step

    def log_step(self, rec):
        self.traces.append(rec.trace)
        if rec.field is not None:
            self.image, self.pos = rec.field, rec.position.copy()


def test_trace_viz_counters_and_field_image(world_of):
    ctrl = make_controller("ebapf_plus")
    cap = _Capture(ctrl, at_step=50)
    res = run_episode(world_of("u_trap"), ctrl, seed=0, recorder=cap)
    assert res.reached_goal
    for t in cap.traces:
        assert np.allclose(t.f_att + t.f_rep + t.f_src, t.f_total)
        pts = dict(t.viz.points)["path"]
        assert len(pts) >= 1 and all(len(p) == 2 for p in pts)
    c = ctrl.counters()
    assert c["equilibria"] == res.equilibria and c["sources_injected"] == res.sources_injected
    assert 1 <= c["replans"] < res.steps / 3  # searched on the trigger, not every step
    img = cap.image
    assert max(img.u.shape) <= IMAGE_SIDE + 1 and np.all(np.isfinite(img.u))
    # the attraction far from walls: the image's potential falls toward the goal along the path
    goal = world_of("u_trap").goal.position
    k = int((goal[0] - img.x0) / img.cell_m), int((goal[1] - img.y0) / img.cell_m)
    assert img.u[k[1], k[0]] < img.u.mean()
