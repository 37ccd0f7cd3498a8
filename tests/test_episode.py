"""Episode runner: determinism, result contract, concave obstacles and random valid worlds."""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ebapf_sim.controllers import ParamError
from ebapf_sim.episode import RESULT_FIELDS, run_episode
from ebapf_sim.physics import Simulation
from ebapf_sim.world import WorldError, world_from_dict


def strip_wall(d):
    return {k: v for k, v in d.items() if k != "wall_time_s"}


def test_different_seeds_differ(world_of):
    w = world_of("paper_wall_gap")
    a = run_episode(w, "ebapf", seed=1, compute_optimal=False)
    b = run_episode(w, "ebapf", seed=2, compute_optimal=False)
    assert not np.array_equal(a.trajectory, b.trajectory)


def test_noisy_sensor_is_deterministic_per_seed(world_of):
    data = {"name": "noisy", "bounds": [0, 0, 12, 8], "robot": {"start": [1.05, 4.05]},
            "goal": {"position": [11.05, 4.05]}, "sensor": {"noise_std": 0.03},
            "obstacles": [{"circle": {"center": [6.05, 4.05], "radius": 0.8}}]}
    w = world_from_dict(data)
    a = run_episode(w, "ebapf", seed=5, max_steps=600, compute_optimal=False)
    b = run_episode(w, "ebapf", seed=5, max_steps=600, compute_optimal=False)
    c = run_episode(w, "ebapf", seed=6, max_steps=600, compute_optimal=False)
    assert np.array_equal(a.trajectory, b.trajectory)
    assert not np.array_equal(a.trajectory, c.trajectory)


def test_result_contract(world_of):
    r = run_episode(world_of("paper_collinear"), "ebapf", seed=0, compute_optimal=True)
    d = r.as_dict()
    assert tuple(d) == RESULT_FIELDS
    assert d["reached_goal"] and d["outcome"] == "reached_goal"
    assert d["steps"] == r.trajectory.shape[0] - 1
    assert d["sim_time_s"] == pytest.approx(d["steps"] * 0.05)
    steps = np.diff(r.trajectory, axis=0)
    assert d["path_length_m"] == pytest.approx(np.hypot(steps[:, 0], steps[:, 1]).sum())
    assert d["optimal_length_m"] is not None and d["path_length_m"] >= d["optimal_length_m"] - 1e-6
    straight = 16.0
    assert d["optimal_length_m"] > straight  # the obstacle is in the way
    assert d["min_clearance_m"] > 0 and d["collisions"] == 0
    goal = np.array([18.05, 6.05])
    assert np.hypot(*(r.trajectory[-1] - goal)) <= 0.3


def test_timeout_outcome(world_of):
    r = run_episode(world_of("paper_collinear"), "ebapf", seed=0, max_steps=50, compute_optimal=False)
    assert r.outcome == "timeout" and r.steps == 50 and not r.reached_goal


def test_unknown_parameter_is_rejected(world_of):
    with pytest.raises(ParamError, match="unknown parameter"):
        run_episode(world_of("paper_collinear"), "apf", params={"nope": 1})
    with pytest.raises(ParamError, match="dt_s"):
        run_episode(world_of("paper_collinear"), "apf", params={"dt_s": "-1"})


U_TRAP = [[4, 3], [7, 3], [7, 7], [4, 7], [4, 6.4], [6.4, 6.4], [6.4, 3.6], [4, 3.6]]


def test_concave_obstacle_is_not_filled_in():
    """A U-shaped polygon keeps its cavity: rays see into it and the robot can drive into it."""
    w = world_from_dict({"name": "u", "bounds": [0, 0, 10, 10.1], "robot": {"start": [1.05, 5.05]},
                         "goal": {"position": [9.05, 5.05]}, "obstacles": [{"polygon": U_TRAP}]})
    sim = Simulation(w, dt=0.05, substeps=5)
    # a ray from outside the mouth into the cup travels to the inner wall at x = 6.4
    hit = sim.raycast(np.array([3.0, 5.0]), np.array([9.0, 5.0]))
    assert hit is not None and hit[0] == pytest.approx(3.4)
    # classical APF drives into the cup and stalls inside it (the convex hull would stop it at x = 4)
    r = run_episode(w, "apf", seed=0, compute_optimal=False)
    assert r.outcome == "stalled"
    assert 4.3 < r.trajectory[-1, 0] < 6.4 - 0.25
    assert r.collisions == 0


@st.composite
def random_worlds(draw):
    n = draw(st.integers(0, 6))
    obstacles = []
    for _ in range(n):
        cx = draw(st.floats(2.0, 10.0))
        cy = draw(st.floats(1.5, 8.5))
        if draw(st.booleans()):
            obstacles.append({"circle": {"center": [cx, cy], "radius": draw(st.floats(0.2, 1.2))}})
        else:
            w_, h_ = draw(st.floats(0.2, 2.0)), draw(st.floats(0.2, 2.0))
            obstacles.append({"polygon": [[cx, cy], [cx + w_, cy], [cx + w_, cy + h_], [cx, cy + h_]]})
    start = [draw(st.floats(0.4, 1.6)), draw(st.floats(0.4, 9.6))]
    goal = [draw(st.floats(10.5, 11.6)), draw(st.floats(0.4, 9.6))]
    return {"name": "h", "bounds": [0, 0, 12, 10], "robot": {"start": start}, "goal": {"position": goal},
            "sensor": {"rays": draw(st.integers(1, 48)), "noise_std": draw(st.sampled_from([0.0, 0.02]))},
            "obstacles": obstacles}


@pytest.mark.slow
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(data=random_worlds(), controller=st.sampled_from(["apf", "ebapf"]), seed=st.integers(0, 2**32 - 1))
def test_random_valid_worlds_run_without_nan(data, controller, seed):
    try:
        w = world_from_dict(data)
    except WorldError:
        return  # an invalid draw (start inside an obstacle, ...) is the loader's business
    r = run_episode(w, controller, seed=seed, max_steps=300, compute_optimal=False)
    assert np.all(np.isfinite(r.trajectory))
    assert math.isfinite(r.path_length_m) and math.isfinite(r.min_clearance_m)
    x0, y0, x1, y1 = w.bounds
    assert np.all((r.trajectory[:, 0] > x0) & (r.trajectory[:, 0] < x1))
    assert np.all((r.trajectory[:, 1] > y0) & (r.trajectory[:, 1] < y1))


def test_world_controller_table_applies_where_it_can(tmp_path):
    from ebapf_sim.episode import split_params
    from ebapf_sim.world import load_world

    f = tmp_path / "w.toml"
    f.write_text('name = "w"\nbounds = [0, 0, 10, 10]\n[robot]\nstart = [1, 1]\n[goal]\nposition = [9, 9]\n'
                 '[controller]\nsigma_deg = 12\nkr = 0.7\n')
    w = load_world(f)
    _, p = split_params("ebapf", {}, w)
    assert (p.sigma_deg, p.kr) == (12.0, 0.7)
    _, p = split_params("apf", {"kr": "0.9"}, w)  # apf has no sigma_deg: skipped; the CLI wins over the file
    assert p.kr == 0.9
    f.write_text(f.read_text().replace("sigma_deg", "sigma_dg"))
    with pytest.raises(ParamError, match=r"w\.toml: controller\.sigma_dg: unknown parameter"):
        split_params("ebapf", {}, load_world(f))


# -- the stepping API ----------------------------------------------------------------------------------

@pytest.mark.slow
def test_episode_steps_reproduce_run_episode_bit_for_bit(world_of):
    from ebapf_sim import Episode

    w = world_of("paper_wall_gap")
    whole = run_episode(w, "ebapf", seed=4, max_steps=800)
    ep = Episode(w, "ebapf", seed=4, max_steps=800)
    obs = ep.reset()
    assert obs.step == 0 and np.array_equal(obs.position, whole.trajectory[0])
    positions = [obs.position]
    while True:
        out = ep.step()
        positions.append(out.observation.position)
        if out.terminated or out.truncated:
            break
    assert np.array_equal(np.array(positions), whole.trajectory)
    assert strip_wall(ep.result().as_dict()) == strip_wall(whole.as_dict())
    assert out.truncated == (whole.outcome == "timeout") and out.terminated == whole.reached_goal
    with pytest.raises(RuntimeError, match="reset"):
        ep.step()
    # reset with the same seed replays the episode; another seed gives another one
    ep.reset(seed=4)
    again = [ep.step().observation.position for _ in range(300)]
    assert np.array_equal(np.array(again), whole.trajectory[1:301])


def test_episode_end_events_and_flags(world_of):
    from ebapf_sim import Episode

    ep = Episode(world_of("paper_collinear"), "apf", seed=0)
    ep.reset()
    kinds = []
    while True:
        out = ep.step()
        kinds += [e.kind for e in out.events]
        if out.terminated or out.truncated:
            break
    # classical APF stalls at the collinear deadlock: terminated (the task ended), not truncated
    assert ep.result().outcome == "stalled" and out.terminated and not out.truncated
    assert kinds.count("equilibrium") == 1 and kinds[-1] == "gave_up"
    ep = Episode(world_of("paper_collinear"), "ebapf", seed=0, max_steps=20)
    ep.reset()
    outs = [ep.step() for _ in range(20)]
    assert outs[-1].truncated and not outs[-1].terminated and [e.kind for e in outs[-1].events] == ["timeout"]
    assert not any(o.truncated for o in outs[:-1])


def test_caller_supplies_the_force():
    """step(force) drives the body directly: a constant force from rest, far from any wall, is F/m·t."""
    from ebapf_sim import Episode

    w = world_from_dict({"name": "open", "bounds": [0, 0, 40, 40], "robot": {"start": [5.05, 20.05], "max_speed": 5.0,
                                                                             "max_force": 10.0},
                         "goal": {"position": [35.05, 20.05]}})
    ep = Episode(w, "apf", seed=0)
    ep.reset()
    for _ in range(10):
        out = ep.step(np.array([0.5, 0.0]))  # 0.5 N on 1 kg for 10 steps of 0.05 s
        assert out.trace is None and not out.terminated
    x = out.observation.position[0] - 5.05
    # Chipmunk moves the body with the velocity it had before each substep, then updates the velocity:
    # over 20 substeps of h = 0.025 s, x = sum_{k=0..19} k * a * h^2 = 190 * a * h^2
    assert x == pytest.approx(0.5 * 0.025**2 * 190, rel=1e-9)
    assert out.observation.velocity[0] == pytest.approx(0.25, rel=1e-9)
    assert ep.result().equilibria == 0


def test_the_stepping_api_refuses_what_it_cannot_use(world_of):
    """A wrong force, seed or order of calls is a clear error, not numpy's or an attribute's."""
    from ebapf_sim import Command, Episode

    ep = Episode(world_of("paper_collinear"), "apf", seed=0)
    with pytest.raises(RuntimeError, match=r"result\(\) before reset\(\)"):
        ep.result()
    ep.reset()
    for bad in [(1.0, 2.0, 3.0), [[1.0, 2.0, 3.0]], [], 5.0, [Command(force=np.zeros(3))]]:
        with pytest.raises(ValueError, match=r"command: a force is \(fx, fy\) in N, got an array of shape"):
            ep.step(bad)
    assert ep.steps == 0
    ep.step([1.0, 0.0])
    ep.step(np.array([[1.0, 0.0]]))
    assert ep.steps == 2
    for seed in (-1, 1.5, True, "3"):
        with pytest.raises(ParamError, match=r"seed: must be an integer >= 0"):
            Episode(world_of("paper_collinear"), "apf", seed=seed)
        with pytest.raises(ParamError, match=r"seed: must be an integer >= 0"):
            ep.reset(seed=seed)
    fleet = Episode(world_of("robots_swap"), "ebapf")
    fleet.reset()
    with pytest.raises(ValueError, match=r"expected 2 forces, an array of shape \(2, 2\), got one of shape \(4,\)"):
        fleet.step(np.zeros(4))
    fleet.step([None, (1.0, 0.0)])


def test_reset_keeps_the_last_seed_it_was_given(world_of):
    from ebapf_sim import Episode

    ep = Episode(world_of("paper_collinear"), "ebapf", seed=0, max_steps=200)
    runs = []
    for seed in (5, None, 0):
        ep.reset(seed=seed)
        while not (out := ep.step()).terminated and not out.truncated:
            pass
        runs.append((ep.seed, ep.result().trajectory.tobytes()))
    assert [r[0] for r in runs] == [5, 5, 0] and runs[0][1] == runs[1][1] != runs[2][1]


def test_a_controller_instance_takes_simulation_parameters_only(world_of, tmp_path):
    """Its own parameters were given when it was made: another key is an error, never dropped in silence;
    the world's [controller] table sets the simulation's keys for it as for a named controller."""
    from ebapf_sim import Episode, make_controller

    w = world_of("paper_collinear")
    for key in ("sigma_deg", "totally_bogus"):
        with pytest.raises(ParamError, match=rf"{key}: not a simulation parameter.*make_controller"):
            Episode(w, make_controller("ebapf"), params={key: 5})
    assert Episode(w, make_controller("ebapf"), params={"dt_s": 0.04}).sim_params.dt_s == 0.04
    f = tmp_path / "w.toml"
    f.write_text('name = "w"\nbounds = [0, 0, 10, 10]\n[robot]\nstart = [1, 1]\n[goal]\nposition = [9, 9]\n'
                 '[controller]\nsigma_deg = 12\ndt_s = 0.04\n')
    from ebapf_sim.world import load_world

    own = load_world(f)
    assert Episode(own, make_controller("apf")).sim_params.dt_s == Episode(own, "apf").sim_params.dt_s == 0.04


def test_robot_dependent_parameters_fail_before_anything_runs(world_of):
    from ebapf_sim import Episode

    with pytest.raises(ParamError, match="dt_s/substeps too large"):
        Episode(world_of("paper_collinear"), "apf", params={"dt_s": 0.5, "substeps": 1})
    with pytest.raises(ParamError, match="source_rho0_m"):
        Episode(world_of("paper_collinear"), "ebapf", params={"source_offset_m": 2.5, "source_rho0_m": 2.6})


def test_automatic_budget_and_cell_follow_the_world():
    from ebapf_sim import Episode
    from ebapf_sim.params import MIN_BUDGET_STEPS

    def world(size, radius):
        return world_from_dict({"name": "s", "bounds": [0, 0, size, size],
                                "robot": {"start": [1.05, 1.05], "radius": radius},
                                "goal": {"position": [size - 1.05, size - 1.05]}})

    small = Episode(world(20.0, 0.25), "apf")
    assert small.sim_params.max_steps == MIN_BUDGET_STEPS and small.sim_params.cell_m == 0.1
    big = Episode(world(256.0, 0.105), "apf")
    # twice the perimeter (2 x 1024 m) at the robot's top speed (1 m/s) in 0.05 s steps
    assert big.sim_params.max_steps == 40960 and big.sim_params.cell_m == pytest.approx(0.042)
    assert Episode(world(256.0, 0.25), "apf", params={"max_steps": 7}).sim_params.max_steps == 7
    r = run_episode(world(20.0, 0.25), "apf", max_steps=5)
    assert r.max_steps == 5 and r.params["max_steps"] == 5 and r.params["cell_m"] == 0.1


def test_the_step_record_holds_each_value_in_its_field(world_of):
    """The episode builds the StepRecord by position: every field must hold what its name says."""
    from ebapf_sim.grid import OccupancyGrid
    from ebapf_sim.sensors import Scan
    from ebapf_sim.types import Command, ControlTrace, FieldImage

    w = world_of("paper_wall_gap")
    seen = []

    class Keep:
        def wants_field(self, step, grid_changed, sources_changed):
            return step % 50 == 0

        def begin(self, world, meta):
            self.dt = meta["params"]["dt_s"]

        def log_step(self, rec):
            seen.append(rec)

        def end(self, result, events):
            self.result = result

    keep = Keep()
    res = run_episode(w, "ebapf", seed=0, max_steps=200, recorder=keep)
    goal = np.asarray(w.goal.position, float)
    assert [r.step for r in seen] == list(range(res.steps))
    for r in seen:
        assert r.time_s == pytest.approx(r.step * keep.dt)
        np.testing.assert_array_equal(r.position, res.trajectory[r.step])
        assert r.velocity.shape == (2,) and np.all(np.isfinite(r.velocity))
        assert isinstance(r.scan, Scan) and isinstance(r.command, Command) and isinstance(r.trace, ControlTrace)
        assert r.distance_to_goal_m == pytest.approx(float(np.hypot(*(r.position - goal))))
        assert r.true_clearance_m >= res.min_clearance_m and math.isfinite(r.true_clearance_m)
        assert isinstance(r.contacts, int) and 0 <= r.contacts <= res.collisions
        assert isinstance(r.grid, OccupancyGrid) and isinstance(r.grid_changed, bool)
        assert (r.field is not None) == (r.step % 50 == 0)
        assert r.field is None or isinstance(r.field, FieldImage)
        assert r.movers is None
    assert min(r.true_clearance_m for r in seen) == pytest.approx(res.min_clearance_m)
