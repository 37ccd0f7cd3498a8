"""ebapf_plus: escapes traps EB-APF cannot, deterministically, with its state exposed in the trace."""

import math
import re
from types import SimpleNamespace

import numpy as np
import pytest

from ebapf_sim.controllers import ParamError, make_controller, make_params
from ebapf_sim.controllers.ebapf_plus import EbapfPlusParams
from ebapf_sim.episode import run_episode
from ebapf_sim.types import NullRecorder
from ebapf_sim.worldgen import generate_world

EXTRA_KEYS = {"mode", "minima", "follow_dir", "stuck_point", "stuck_distance_m", "followed_point", "f_vortex",
              "f_hold", "f_mem", "follow_budget_m", "followed_m", "leave_bound_m"}


@pytest.mark.parametrize("stem", ["u_trap", "staggered_walls"])
@pytest.mark.parametrize("seed", [0, 1])
def test_escapes_traps_where_ebapf_does_not(world_of, stem, seed):
    world = world_of(stem)
    plus = run_episode(world, "ebapf_plus", seed=seed, compute_optimal=False)
    assert plus.reached_goal, plus.outcome
    assert plus.collisions == 0
    base = run_episode(world, "ebapf", seed=seed, max_steps=plus.steps + 500, compute_optimal=False)
    assert not base.reached_goal


def test_alias_is_the_same_controller(world_of):
    world = world_of("u_trap")
    a = run_episode(world, "ebapf_plus", seed=2, compute_optimal=False)
    b = run_episode(world, "ebapf_mem", seed=2, compute_optimal=False)
    assert b.controller == "ebapf_mem"
    assert np.array_equal(a.trajectory, b.trajectory)


def test_defaults_and_validation():
    p = make_params("ebapf_plus")
    assert isinstance(p, EbapfPlusParams) and p.max_equilibria == 0
    assert make_params("ebapf_plus", {"follow_vortex": "3.5"}).follow_vortex == 3.5
    assert make_params("ebapf_plus", {"border_reverse": "false"}).border_reverse is False
    assert make_params("ebapf_plus", {"leave_memory": "false"}).leave_memory is False
    assert p.leave_memory is True and p.passage_probe_m == 2.5 and p.endpoint_jump_m > 0
    assert p.wavefront_cell_m > 0 and make_params("ebapf_plus", {"wavefront_cell_m": "0"}).wavefront_cell_m == 0
    bad = [{"follow_vortex": "-1"}, {"follow_vortex": "nan"}, {"mem_radius": "0"}, {"mem_radius_max": "0.5"},
           {"follow_after": "0"}, {"follow_att_scale": "1.5"}, {"follow_tie": "1"}, {"leave_margin": "-0.1"},
           {"follow_clearance": "3.0"}, {"goal_rep_radius": "-1"}, {"passage_follow_after": "-1"},
           {"sigma_deg": "-5"}, {"follow_vortx": "1"}, {"endpoint_jump_m": "-1"}, {"endpoint_tie_m": "nan"},
           {"leave_memory": "maybe"}, {"wavefront_cell_m": "-0.1"}, {"wavefront_look_m": "nan"},
           {"wavefront_tie": "1"}]
    for kw in bad:
        with pytest.raises(ParamError):
            make_params("ebapf_plus", kw)


class _Capture(NullRecorder):
    """Keeps every trace; asks for the field image once, at the first step in follow mode."""

    def __init__(self, ctrl):
        self.ctrl = ctrl
        self.traces = []
        self.follow_image = None
        self._want = True

    def wants_field(self, step, grid_changed, sources_changed):
        return self._want and self.ctrl.mode == "follow"

    def log_step(self, rec):
        self.traces.append(rec.trace)
        if rec.field is not None:
            saved, self.ctrl.minima = self.ctrl.minima, []
            without = self.ctrl.field_image(SimpleNamespace(grid=rec.grid))
            self.ctrl.minima = saved
            self.follow_image = (rec.field, without, saved[0])
            self._want = False


def test_trace_exposes_the_documented_state(world_of):
    ctrl = make_controller("ebapf_plus")
    cap = _Capture(ctrl)
    res = run_episode(world_of("u_trap"), ctrl, seed=0, recorder=cap, compute_optimal=False)
    assert res.reached_goal
    assert all(set(t.extra) >= EXTRA_KEYS for t in cap.traces)
    modes = [t.extra["mode"] for t in cap.traces]
    assert set(modes) == {"descent", "follow"}
    for t in cap.traces:
        x = t.extra
        assert np.allclose(t.f_att + t.f_rep + t.f_src, t.f_total)
        if not t.sources:  # f_src = paper sources + bumps + hold + vortex
            assert np.allclose(t.f_src, x["f_vortex"] + x["f_hold"] + x["f_mem"])
        if x["mode"] == "follow":
            assert x["follow_dir"] in (-1, 1)
            assert x["stuck_point"] is not None and math.isfinite(x["stuck_distance_m"])
            assert x["leave_bound_m"] <= x["stuck_distance_m"]
            assert np.linalg.norm(x["f_vortex"]) == pytest.approx(ctrl.params.follow_vortex)
        else:
            assert x["follow_dir"] == 0 and not np.any(x["f_vortex"]) and not np.any(x["f_hold"])
    last = cap.traces[-1].extra["minima"]
    assert last and all(len(m) == 4 and m[2] > 0 and m[3] >= 1 for m in last)
    # the image shows the remembered minimum's bump (and nothing else changes far from it)
    img, without, m = cap.follow_image
    assert img.u.shape == img.fx.shape == without.u.shape and np.all(np.isfinite(img.u))
    ix, iy = int((m.x - img.x0) / img.cell_m), int((m.y - img.y0) / img.cell_m)
    diff = img.u.astype(float) - without.u.astype(float)
    assert diff[iy, ix] > 0.1
    assert diff[5, 5] == pytest.approx(0.0, abs=1e-5)


# Generated worlds an earlier version lost: corridor 6 and 24 (a dead-end corner latched as a passage by a
# 1 m probe: random sources forever), corridor 19 (passing the stuck point on the opposite corridor wall
# counted as a loop).
@pytest.mark.parametrize(("kind", "seed"), [("corridor", 6), ("corridor", 19), ("corridor", 24)])
def test_generated_worlds_the_earlier_version_lost(kind, seed):
    res = run_episode(generate_world(kind, seed), "ebapf_plus", seed=seed, compute_optimal=False)
    assert res.reached_goal, res.outcome
    assert res.collisions == 0


def test_leave_memory_makes_the_leave_bound_fall():
    """A follow from a minimum whose last follow left and led back must do better than that leave."""
    res = run_episode(generate_world("maze", 14), "ebapf_plus", seed=14, compute_optimal=False)
    ends = [re.search(r"([0-9.]+) m reachable, leave bound ([0-9.]+) m", e.detail) for e in res.events
            if e.kind == "follow_end"]
    assert ends and all(ends)
    pairs = [(float(m.group(1)), float(m.group(2))) for m in ends]
    assert all(bound <= reach for reach, bound in pairs)
    assert any(bound < reach for reach, bound in pairs)  # the remembered leave was the binding bound
    off = run_episode(generate_world("maze", 14), "ebapf_plus", seed=14, params={"leave_memory": False},
                      compute_optimal=False)
    assert all("leave bound" in e.detail for e in off.events if e.kind == "follow_end")
    assert all(re.search(r"([0-9.]+) m reachable, leave bound \1 m", e.detail)
               for e in off.events if e.kind == "follow_end")


# (world, episode seed) pairs lost while the turning direction came from the local scan only: the follow
# phase went back the way the robot had come (or a border reversal turned it onto the long way) and used
# up its budget; the optimistic wavefront on the known map picks the way toward unexplored space.
@pytest.mark.parametrize(("kind", "world_seed", "seed"), [("corridor", 22, 1), ("corridor", 9, 0), ("maze", 22, 0)])
def test_wavefront_turning_choice(kind, world_seed, seed):
    world = generate_world(kind, world_seed)
    res = run_episode(world, "ebapf_plus", seed=seed, compute_optimal=False)
    assert res.reached_goal, res.outcome
    assert res.collisions == 0
    assert any("optimistic shortest path" in e.detail for e in res.events if e.kind == "follow_start")
    off = run_episode(world, "ebapf_plus", seed=seed, params={"wavefront_cell_m": 0}, max_steps=res.steps,
                      compute_optimal=False)
    assert not off.reached_goal
