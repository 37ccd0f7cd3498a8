"""Scenes that move: mover kinematics in physics, the sensor against movers and robots, the forgetting
map, contacts by kind, fleets (determinism, results, bench rows, recordings) and the static worlds kept.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from ebapf_sim import Episode, run_episode
from ebapf_sim.grid import CARVE_MARGIN_CELLS, OccupancyGrid
from ebapf_sim.moving import MovingShapes
from ebapf_sim.physics import Simulation
from ebapf_sim.sensors import Scan
from ebapf_sim.world import world_from_dict

DT = 0.05


def scene(*, movers=(), robots=None, obstacles=(), size=10.0, robot=None, goal=None, rays=36, noise=0.0):
    """A square world with ``movers`` and either ``robots`` ([[robots]]) or one robot."""
    data = {"name": "scene", "bounds": [0.0, 0.0, size, size], "sensor": {"rays": rays, "noise_std": noise},
            "obstacles": [{"polygon": [list(p) for p in o]} for o in obstacles], "movers": list(movers)}
    if robots is not None:
        data["robots"] = robots
    else:
        data["robot"] = {"start": list(robot or (1.0, 1.0))}
        data["goal"] = {"position": list(goal or (size - 1.0, size - 1.0))}
    return world_from_dict(data)


CIRCLE_MOVER = {"circle": {"center": [5.0, 2.0], "radius": 0.4}, "path": [[5.0, 2.0], [5.0, 8.0]], "speed": 0.7}
SQUARE_MOVER = {"polygon": [[7.0, 7.0], [7.6, 7.0], [7.6, 7.6], [7.0, 7.6]],
                "path": [[7.3, 7.3], [2.0, 7.3], [2.0, 4.0]], "speed": 0.5, "mode": "loop", "start_offset_m": 1.25}


# --- kinematics --------------------------------------------------------------------------------------


def test_movers_are_exactly_on_their_paths_at_every_control_instant():
    w = scene(movers=[CIRCLE_MOVER, SQUARE_MOVER])
    sim = Simulation(w, dt=DT, substeps=2)
    for n in range(1, 400):
        sim.step(np.zeros(2))
        want = np.array([m.position(n * DT) for m in w.movers])
        assert np.array_equal(sim.mover_positions(), want), n
    # bounce: 6 m at 0.7 m/s, so back at the start after 2 * 6 / 0.7 s
    circle = w.movers[0]
    assert circle.position(12.0 / 0.7) == pytest.approx((5.0, 2.0), abs=1e-12)
    assert circle.position(6.0 / 0.7 + 1.0) == pytest.approx((5.0, 8.0 - 0.7), abs=1e-12)


def test_a_mover_pushes_a_robot_in_its_way_and_the_contact_is_a_mover_contact():
    w = scene(movers=[{"circle": {"center": [2.0, 5.0], "radius": 0.4}, "path": [[2.0, 5.0], [8.0, 5.0]],
                       "speed": 0.8}], robot=(5.0, 5.0), goal=(9.0, 9.0))
    sim = Simulation(w, dt=DT, substeps=2)
    for _ in range(100):  # the robot holds still (no force); the mover reaches it after ~2.6 s
        sim.step(np.zeros(2))
    assert sim.contacts_by_kind[0].tolist() == [0, 1, 0]
    assert sim.position[0] > 5.0 + 0.1  # it was pushed along +x


def test_contacts_are_counted_by_kind_for_every_robot():
    robots = [{"start": [3.0, 5.0], "goal": [9.0, 9.0]}, {"start": [5.0, 5.0], "goal": [9.0, 1.0]}]
    w = scene(robots=robots)
    sim = Simulation(w, dt=DT, substeps=2)
    push = np.array([[10.0, 0.0], [0.0, 0.0]])  # robot 0 drives into robot 1
    for _ in range(40):
        sim.step(push)
    assert sim.contacts_by_kind[:, 2].tolist() == [1, 1]
    assert sim.contacts_by_kind[:, 0].tolist() == [0, 0]
    wall = np.array([[0.0, 0.0], [0.0, -10.0]])  # robot 1 drives into the bottom wall
    for _ in range(120):
        sim.step(wall)
    assert sim.contacts_by_kind[1, 0] == 1


# --- sensing ------------------------------------------------------------------------------------------


def test_the_sensor_sees_movers_and_other_robots_as_pymunk_does():
    robots = [{"start": [1.5, 1.5], "goal": [8.5, 8.5]}, {"start": [3.5, 2.0], "goal": [8.5, 1.5]},
              {"start": [1.5, 4.0], "goal": [1.5, 8.5]}]
    w = scene(movers=[CIRCLE_MOVER, SQUARE_MOVER], robots=robots, obstacles=[[(6, 3), (7, 3), (7, 4)]], rays=180)
    ep = Episode(w, "ebapf", seed=0)
    ep.reset()
    for _ in range(60):
        ep.step()
        for agent in ep.agents:
            if agent.outcome != "running":
                continue
            scan = agent.obs.scan
            origin = scan.origin
            for i in range(0, scan.ranges.shape[0], 7):
                end = origin + 3.0 * np.array([math.cos(scan.angles[i]), math.sin(scan.angles[i])])
                hit = ep.sim.raycast(origin, end, k=agent.index)
                if hit is None:
                    assert not scan.hit[i]
                else:
                    assert scan.hit[i]
                    assert scan.ranges[i] == pytest.approx(hit[0], abs=1e-9)


def test_moving_shapes_cast_hits_circles_and_segments_exactly():
    shapes = MovingShapes(circles=np.array([[3.0, 0.0, 0.5]]),
                          segments=np.array([[[1.0, -1.0], [1.0, 1.0]], [[0.0, 2.0], [2.0, 2.0]]]))
    dirs = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [math.sqrt(0.5), math.sqrt(0.5)]])
    ranges = np.full(4, 3.0)
    r, hit = shapes.cast(np.zeros(2), dirs, ranges, np.zeros(4, bool))
    assert r[0] == pytest.approx(1.0) and hit[0]            # the segment at x = 1 hides the circle
    assert r[1] == pytest.approx(2.0) and hit[1]            # the segment y = 2
    assert r[2] == 3.0 and not hit[2]                       # nothing behind
    assert r[3] == pytest.approx(math.sqrt(2.0)) and hit[3]  # through (1, 1), the segment's end


# --- the map forgets -----------------------------------------------------------------------------------


def _scan(origin, ends, hit):
    origin = np.asarray(origin, float)
    ends = np.asarray(ends, float)
    d = ends - origin
    return Scan(origin=origin, angles=np.arctan2(d[:, 1], d[:, 0]), ranges=np.hypot(d[:, 0], d[:, 1]),
                hit=np.asarray(hit, bool), points=ends)


def test_a_forgetting_grid_clears_what_a_beam_sees_through_and_keeps_what_it_hits():
    g = OccupancyGrid((0.0, 0.0, 10.0, 10.0), 0.1, forget=True)
    g.integrate(_scan((1.0, 1.05), [(3.05, 1.05), (1.05, 3.05)], [True, True]))
    assert g.n_occupied == 2
    # the thing at x = 3.05 went away: a beam along y = 1.05 now ends on a wall at x = 6.05
    g.integrate(_scan((1.0, 1.05), [(6.05, 1.05)], [True]))
    assert not g.occ[10, 30] and g.occ[10, 60] and g.occ[30, 10]
    assert g.removed == 1 and g.n_occupied == 2
    assert {tuple(np.round(c, 2)) for c in g.occupied_centers} == {(6.05, 1.05), (1.05, 3.05)}
    # the cells just short of a hit are kept (the margin), the hit cell itself is marked again
    g.integrate(_scan((1.0, 1.05), [(6.05 - 0.5 * CARVE_MARGIN_CELLS * 0.1, 1.05)], [True]))
    assert g.occ[10, 60]


def test_a_hits_only_grid_never_forgets():
    g = OccupancyGrid((0.0, 0.0, 10.0, 10.0), 0.1)
    g.integrate(_scan((1.0, 1.05), [(3.05, 1.05)], [True]))
    g.integrate(_scan((1.0, 1.05), [(6.05, 1.05)], [True]))
    assert g.occ[10, 30] and g.occ[10, 60] and g.removed == 0


def _ghosts(world, grid):
    """Known cells farther than 1.5 cells from every static wall: what moved, remembered."""
    c = grid.occupied_centers
    if c.shape[0] == 0:
        return 0
    e = world.edges()
    a, b = e[:, 0][None], e[:, 1][None]
    ab = b - a
    t = np.clip(np.einsum("nkj,nkj->nk", c[:, None] - a, np.broadcast_to(ab, (c.shape[0], *ab.shape[1:])))
                / np.einsum("nkj,nkj->nk", ab, ab), 0.0, 1.0)
    d = np.linalg.norm(a + t[..., None] * ab - c[:, None], axis=2).min(axis=1)
    return int((d > 1.5 * grid.cell_m).sum())


def test_the_map_forgets_a_mover_that_has_passed():
    w = scene(movers=[{"circle": {"center": [4.0, 1.0], "radius": 0.4}, "path": [[4.0, 1.0], [4.0, 9.0]],
                       "speed": 0.8}], robot=(2.0, 5.0), goal=(9.0, 9.0))
    ghosts = {}
    for forget in ("on", "off"):
        ep = Episode(w, "ebapf", params={"map_forget": forget}, seed=0)
        ep.reset()
        for _ in range(200):  # the robot holds still (its own force is zero) while the mover passes by
            ep.step(np.zeros(2))
        ghosts[forget] = _ghosts(w, ep.grid)
    assert ghosts["off"] > 20  # a hits-only map keeps the mover's whole track
    assert ghosts["on"] <= 8   # a forgetting map keeps at most the face of the mover where it is now


def test_map_forget_auto_follows_the_world():
    static = scene()
    moving = scene(movers=[CIRCLE_MOVER])
    for world, want in ((static, False), (moving, True)):
        ep = Episode(world, "ebapf")
        ep.reset()
        assert ep.grid.forget is want


# --- fleets --------------------------------------------------------------------------------------------


def fleet(noise=0.0):
    robots = [{"start": [1.0, 5.0], "goal": [9.0, 5.0]}, {"start": [9.0, 5.0], "goal": [1.0, 5.0]},
              {"start": [5.0, 1.0], "goal": [5.0, 9.0], "controller": "ebapf_plus"}]
    return scene(robots=robots, obstacles=[[(3.0, 3.0), (4.0, 3.0), (4.0, 4.0), (3.0, 4.0)]], noise=noise)


def test_a_fleet_is_deterministic_per_seed():
    w = fleet(noise=0.01)  # sensor noise: the seed matters from the first step
    a = run_episode(w, "ebapf", seed=3, max_steps=600)
    b = run_episode(w, "ebapf", seed=3, max_steps=600)
    c = run_episode(w, "ebapf", seed=4, max_steps=600)
    for ra, rb in zip(a.robots, b.robots, strict=True):
        assert np.array_equal(ra.trajectory, rb.trajectory)
        assert ra.as_dict() | {"wall_time_s": 0} == rb.as_dict() | {"wall_time_s": 0}
    assert any(not np.array_equal(ra.trajectory, rc.trajectory) for ra, rc in zip(a.robots, c.robots, strict=True))


def test_a_fleet_result_lists_every_robot_and_totals():
    res = run_episode(fleet(), "ebapf", seed=0, max_steps=1500)
    d = res.as_dict()
    assert "robot" not in d and [r["robot"] for r in d["robots"]] == [0, 1, 2]
    assert [r["controller"] for r in d["robots"]] == ["ebapf", "ebapf", "ebapf_plus"]
    assert d["controller"] == "ebapf+ebapf_plus"
    assert d["reached_goal"] == all(r["reached_goal"] for r in d["robots"])
    for key in ("collisions", "contacts_static", "contacts_mover", "contacts_robot", "equilibria"):
        assert d[key] == sum(r[key] for r in d["robots"])
    assert d["collisions"] == d["contacts_static"] + d["contacts_mover"] + d["contacts_robot"]
    assert d["steps"] == max(r["steps"] for r in d["robots"])
    assert json.dumps(d)  # plain values


def test_a_robot_that_finished_stays_put_as_an_obstacle():
    robots = [{"start": [1.0, 5.0], "goal": [2.0, 5.0]}, {"start": [9.0, 9.0], "goal": [1.0, 1.0]}]
    ep = Episode(scene(robots=robots), "ebapf", seed=0)
    ep.reset()
    while ep.agents[0].outcome == "running":
        ep.step()
    parked = ep.sim.robot_position(0)
    for _ in range(40):
        if ep.outcome != "running":
            break
        ep.step()
    assert np.hypot(*(ep.sim.robot_position(0) - parked)) < 0.05
    assert np.hypot(*ep.sim.robot_velocity(0)) < 1e-9 or ep.agents[1].outcome != "running"


# --- static worlds are as they were --------------------------------------------------------------------


def test_a_static_world_keeps_the_hits_only_map_and_one_robot_results(world_of):
    w = world_of("paper_wall_gap")
    assert not w.dynamic
    res = run_episode(w, "ebapf", seed=0)
    d = res.as_dict()
    assert d["robot"] == 0 and "robots" not in d
    assert (d["contacts_mover"], d["contacts_robot"]) == (0, 0)
    assert d["collisions"] == d["contacts_static"]


# --- recordings ----------------------------------------------------------------------------------------


def test_a_fleet_with_movers_is_recorded_under_robots_and_world_movers(tmp_path):
    from rerun.chunk import RrdReader

    from ebapf_sim.recording import RerunRecorder, read_component
    from tests.test_recording import static_columns, verify

    robots = [{"start": [1.0, 5.0], "goal": [9.0, 5.0]}, {"start": [9.0, 3.0], "goal": [1.0, 3.0]}]
    w = scene(robots=robots, movers=[CIRCLE_MOVER])
    path = tmp_path / "fleet.rrd"
    res = run_episode(w, "ebapf", seed=0, max_steps=120, recorder=RerunRecorder(path))
    assert verify(path).returncode == 0
    reader = RrdReader(str(path))
    for k, r in enumerate(res.robots):
        steps, _, rows = read_component(reader, f"/robots/{k}", "Points2D:positions")
        got = np.array([row[0] for row in rows])
        assert np.array_equal(got, r.trajectory[: got.shape[0]].astype(np.float32))
        scan_steps, _, _ = read_component(reader, f"/robots/{k}/scan", "LineStrips2D:strips")
        assert scan_steps.shape[0] == r.steps
        occ_steps, _, _ = read_component(reader, f"/robots/{k}/map/occupancy", "Points2D:positions")
        assert occ_steps.shape[0] > 0
    steps, _, rows = read_component(reader, "/world/movers/0", "Transform3D:translation")
    want = np.array([w.movers[0].position(s * DT) for s in steps])
    np.testing.assert_allclose(np.array([row[0][:2] for row in rows]), want, atol=1e-5)
    static = static_columns(reader)
    for top in ("/world", "/robots/0", "/robots/1"):  # y-up, once per subtree
        assert static[top]["Transform3D:scale"] == [[1.0, -1.0, 1.0]]
    assert "/robots" not in static or "Transform3D:scale" not in static["/robots"]
    assert "/robot" not in static and "/robots/0/field/surface" not in static


# --- controllers among things that move ----------------------------------------------------------------


def test_every_controller_meets_an_equilibrium_in_a_moving_world_without_crashing(world_of):
    w = world_of("mover_doorway")
    for name in ("apf", "ebapf", "ebapf_plus"):
        res = run_episode(w, name, seed=0, max_steps=700)
        assert res.equilibria >= 1, name  # the person in the doorway holds every one of them up
        assert res.contacts_static == 0, name


def test_a_forgetting_map_lets_apf_through_a_gap_a_person_has_left():
    wall = [[(4.8, 0.0), (5.2, 0.0), (5.2, 3.8), (4.8, 3.8)], [(4.8, 6.2), (5.2, 6.2), (5.2, 10.0), (4.8, 10.0)]]
    person = {"circle": {"center": [5.0, 1.0], "radius": 0.9}, "path": [[5.0, 1.0], [5.0, 9.0]], "speed": 0.5,
              "start_offset_m": 0.8}  # in the 2.4 m gap when the robot gets there
    w = scene(movers=[person], obstacles=wall, robot=(1.0, 5.0), goal=(9.0, 5.0))
    assert run_episode(w, "apf", seed=0).reached_goal
    kept = run_episode(w, "apf", seed=0, params={"map_forget": "off"})
    assert kept.outcome == "stalled"  # a hits-only map remembers the person in the gap: apf gives up there


def test_apf_waits_in_a_world_that_moves_then_gives_up():
    trap = [[(5.0, 3.0), (6.0, 3.0), (6.0, 7.0), (5.0, 7.0), (5.0, 6.5), (5.5, 6.5), (5.5, 3.5), (5.0, 3.5)]]
    u = scene(obstacles=trap, robot=(1.0, 5.0), goal=(9.0, 5.0))
    static = run_episode(u, "apf", seed=0)
    assert static.outcome == "stalled" and static.equilibria == 1  # a static world: the paper's apf
    # the same trap with a person pacing behind the robot: apf waits max_waits windows, then gives up
    person = {"circle": {"center": [2.5, 2.5], "radius": 0.3}, "path": [[2.5, 2.5], [2.5, 7.5]], "speed": 0.6}
    busy = run_episode(scene(obstacles=trap, movers=[person], robot=(1.0, 5.0), goal=(9.0, 5.0)), "apf", seed=0)
    waits = [e for e in busy.events if e.kind == "equilibrium" and "a world that moves" in e.detail]
    assert busy.outcome == "stalled" and len(waits) == 5 and busy.equilibria == 6
    assert run_episode(u, "apf", seed=0, params={"max_waits": 0, "map_forget": "on"}).equilibria == 1


def test_the_gym_env_draws_the_movers_and_refuses_a_fleet(world_of):
    gym = pytest.importorskip("gymnasium")
    import ebapf_sim.gym  # noqa: F401  (registers the env)
    from ebapf_sim.controllers import ParamError
    from ebapf_sim.gym.raster import MOVER

    env = gym.make("ebapf_sim/Nav-v0", world=world_of("mover_doorway"), render_mode="rgb_array")
    env.reset(seed=0)
    for _ in range(30):
        env.step(np.zeros(2, dtype=np.float32))
    img = env.render()
    raster = env.unwrapped._raster
    at = env.unwrapped.episode.sim.mover_positions()[0]
    assert tuple(img[raster.pixel(at)]) == MOVER
    env.close()
    with pytest.raises(ParamError, match="the Gymnasium env drives one robot"):
        gym.make("ebapf_sim/Nav-v0", world=world_of("robots_swap"))
    import dataclasses

    one = dataclasses.replace(world_of("robots_swap"), robots=world_of("robots_swap").robots[:1])  # a fleet of one
    assert one.multi_robot
    with pytest.raises(ParamError, match="the Gymnasium env drives one robot"):
        gym.make("ebapf_sim/Nav-v0", world=one)


def _segment_meets_box(o, e, lo, hi):
    """Whether the segment o -> e meets the open box (lo, hi) (Liang-Barsky clipping)."""
    t0, t1 = 0.0, 1.0
    d = e - o
    for k in range(2):
        if d[k] == 0.0:
            if not lo[k] < o[k] < hi[k]:
                return False
            continue
        a, b = (lo[k] - o[k]) / d[k], (hi[k] - o[k]) / d[k]
        t0, t1 = max(t0, min(a, b)), min(t1, max(a, b))
    return t0 < t1


def test_carving_clears_exactly_the_known_cells_a_beam_crosses():
    rng = np.random.default_rng(5)
    for trial in range(20):
        g = OccupancyGrid((0.0, 0.0, 8.0, 8.0), 0.1, forget=True)
        g.mark_points(rng.uniform(0.0, 8.0, (1500, 2)))
        before = {int(c) for c in np.flatnonzero(g._flat)}
        origin = rng.uniform(2.0, 6.0, 2)
        ang = rng.uniform(-math.pi, math.pi, 12)
        reach = rng.uniform(0.3, 2.5, 12)
        ends = origin + np.column_stack([np.cos(ang), np.sin(ang)]) * (reach + CARVE_MARGIN_CELLS * 0.1)[:, None]
        g._carve(_scan(origin, ends, np.zeros(12, bool)))
        cleared = before - {int(c) for c in np.flatnonzero(g._flat)}
        want = set()
        for c in before:
            iy, ix = divmod(c, g.nx)
            lo, hi = np.array([ix, iy]) * 0.1, np.array([ix + 1, iy + 1]) * 0.1
            if any(_segment_meets_box(origin, origin + r * np.array([math.cos(a), math.sin(a)]), lo, hi)
                   for a, r in zip(ang, reach, strict=True)):
                want.add(c)
        assert cleared == want, trial
        # the bookkeeping still holds: every known cell has its row, and the rows hold their centres
        rows = g._cell_of_slot[: g.n_occupied]
        assert set(rows.tolist()) == {int(c) for c in np.flatnonzero(g._flat)}
        iy, ix = np.divmod(rows, g.nx)
        np.testing.assert_allclose(g.occupied_centers, g.center(ix, iy))


def test_the_compiled_mover_track_is_the_spec_bit_for_bit():
    from ebapf_sim.moving import MoverTrack

    loop3 = {"circle": {"center": [3.0, 3.0], "radius": 0.2}, "path": [[3, 3], [3, 3.5], [4, 3.5]], "speed": 0.3,
             "mode": "loop", "start_offset_m": 7.3}
    w = scene(movers=[CIRCLE_MOVER, SQUARE_MOVER, loop3])
    track = MoverTrack(w)
    for n in range(0, 20000, 7):
        t = n * DT
        assert np.array_equal(track.positions(t), np.array([m.position(t) for m in w.movers])), n
