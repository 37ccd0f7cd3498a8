"""Worlds that move: ``[[movers]]`` and ``[[robots]]`` — loading, strict validation (one exact line per
problem), exact mover kinematics, and the round trip through ``to_toml``."""

from __future__ import annotations

import copy
import dataclasses
import math
import re
import tomllib

import pytest
import shapely

from ebapf_sim.controllers import controller_names
from ebapf_sim.world import GoalSpec, RobotSpec, WorldError, load_world, world_from_dict
from ebapf_sim.world.spec import AgentSpec, MoverSpec
from tests.conftest import WORLDS

# 10 x 10 m; obstacles[0] a 1 x 4 m block on the floor. Two robots (west to east along y = 5, east to
# west along y = 7); movers[0] a disc of radius 0.5 going up and down x = 7, movers[1] a 2 x 1 m box
# looping along y = 8.5.
BASE = {
    "name": "dyn",
    "bounds": [0.0, 0.0, 10.0, 10.0],
    "obstacles": [{"polygon": [[4.0, 0.0], [5.0, 0.0], [5.0, 4.0], [4.0, 4.0]]}],
    "robots": [{"start": [1.0, 5.0], "goal": [9.0, 5.0]},
               {"start": [9.0, 7.0], "goal": [1.0, 7.0]}],
    "movers": [{"circle": {"center": [0.0, 0.0], "radius": 0.5}, "path": [[7.0, 1.0], [7.0, 9.0]], "speed": 0.5},
               {"polygon": [[0, 0], [2, 0], [2, 1], [0, 1]], "path": [[2.0, 8.5], [3.0, 8.5]], "speed": 1,
                "mode": "loop"}],
}
ONE_ROBOT = {"robot": {"start": [1.0, 5.0]}, "goal": {"position": [9.0, 5.0]}}
DELETE = object()


def patched(changes: dict, base: dict = BASE) -> dict:
    """``base`` with ``{"robots[1].radius": 0.3, "movers[0].mode": DELETE, ...}`` applied."""
    data = copy.deepcopy(base)
    for path, value in changes.items():
        *parents, last = re.findall(r"[^.\[\]]+", path)
        node = data
        for part in parents:
            node = node[int(part)] if part.isdigit() else node[part]
        index = int(last) if last.isdigit() else last
        if value is DELETE:
            del node[index]
        else:
            node[index] = value
    return data


def error(data: dict) -> str:
    with pytest.raises(WorldError) as info:
        world_from_dict(data, source="w.toml")
    return str(info.value)


def one_robot(**changes) -> dict:
    data = {k: v for k, v in copy.deepcopy(BASE).items() if k != "robots"}
    return patched(changes, {**data, **copy.deepcopy(ONE_ROBOT)})


# --- valid files -------------------------------------------------------------------------------------


def test_robots_and_movers_load_with_defaults():
    world = world_from_dict(BASE)
    assert world.multi_robot and world.dynamic
    assert world.robots == (AgentSpec(robot=RobotSpec(start=(1.0, 5.0)), goal=GoalSpec(position=(9.0, 5.0))),
                            AgentSpec(robot=RobotSpec(start=(9.0, 7.0)), goal=GoalSpec(position=(1.0, 7.0))))
    assert world.agents == world.robots
    assert (world.robot, world.goal) == (world.robots[0].robot, world.robots[0].goal)  # the first robot's
    disc, box = world.movers
    assert disc == MoverSpec(path=((7.0, 1.0), (7.0, 9.0)), speed_mps=0.5, mode="bounce", start_offset_m=0.0,
                             radius_m=0.5)
    assert (disc.kind, box.kind) == ("circle", "polygon")
    assert box.vertices == ((-1.0, -0.5), (1.0, -0.5), (1.0, 0.5), (-1.0, 0.5))  # relative to its centroid
    assert box.mode == "loop" and box.speed_mps == 1.0
    assert all(isinstance(v, float) for v in box.path[0] + (box.speed_mps,))


def test_every_robot_key_is_read():
    data = patched({"robots[1]": {"start": [9, 7], "goal": [1, 7], "radius": 0.3, "mass": 2, "max_speed": 1.5,
                                  "max_force": 12, "heading_deg": 180, "goal_tolerance": 0.2,
                                  "controller": "ebapf"}})
    agent = world_from_dict(data).robots[1]
    assert agent == AgentSpec(robot=RobotSpec(start=(9.0, 7.0), radius_m=0.3, mass_kg=2.0, max_speed_mps=1.5,
                                              max_force_n=12.0, heading_deg=180.0),
                              goal=GoalSpec(position=(1.0, 7.0), tolerance_m=0.2), controller="ebapf")
    assert world_from_dict(BASE).robots[1].controller is None  # the CLI's -c then


@pytest.mark.parametrize("name", controller_names())
def test_every_registered_controller_may_be_named(name):
    assert world_from_dict(patched({"robots[0].controller": name})).robots[0].controller == name


def test_one_robots_table_is_a_fleet_of_one():
    world = world_from_dict(patched({"robots[1]": DELETE}))
    assert world.multi_robot and len(world.agents) == 1
    assert world.robot == RobotSpec(start=(1.0, 5.0))


def test_one_robot_world_with_movers_keeps_robot_and_goal():
    world = world_from_dict(one_robot())
    assert not world.multi_robot and world.robots == () and world.dynamic
    assert world.agents == (AgentSpec(robot=world.robot, goal=world.goal),)
    assert len(world.movers) == 2


def test_polygon_mover_is_drawn_anywhere_and_stored_ccw_about_its_centroid():
    cw_far_away = [[20, 20], [20, 22], [24, 22], [24, 20]]  # outside the bounds, clockwise: only its form counts
    box = world_from_dict(patched({"movers[1].polygon": cw_far_away})).movers[1]
    assert box.vertices == ((-2.0, -1.0), (2.0, -1.0), (2.0, 1.0), (-2.0, 1.0))  # reversed, first vertex first
    triangle = world_from_dict(patched({"movers[1].polygon": [[0, 0], [1, 0], [0.3, 0.7]]})).movers[1]
    c = shapely.Polygon(triangle.vertices).centroid
    assert math.hypot(c.x, c.y) < 1e-12
    assert shapely.Polygon(triangle.vertices).exterior.is_ccw
    np_outline = triangle.outline((2.0, 8.5))
    assert shapely.Polygon(np_outline).centroid.distance(shapely.Point(2.0, 8.5)) < 1e-12


def test_repeated_waypoints_are_dropped_and_a_loop_needs_no_closing_copy():
    bounce = patched({"movers[0].path": [[7, 1], [7, 1], [7, 5], [7, 9], [7, 9]]})
    assert world_from_dict(bounce).movers[0].path == ((7.0, 1.0), (7.0, 5.0), (7.0, 9.0))
    loop = patched({"movers[1].path": [[2, 8.5], [3, 8.5], [2, 8.5]]})
    assert world_from_dict(loop).movers[1].path == ((2.0, 8.5), (3.0, 8.5))
    there_and_back = patched({"movers[0].path": [[7, 1], [7, 9], [7, 1]]})  # bounce: the copy is a real leg
    assert world_from_dict(there_and_back).movers[0].path == ((7.0, 1.0), (7.0, 9.0), (7.0, 1.0))


def test_movers_may_cross_obstacles_and_goals_and_just_touch_a_start():
    over_block = patched({"movers[0].path": [[4.5, 1.0], [4.5, 9.0]]})  # through obstacles[0]
    assert world_from_dict(over_block).movers[0].path[0] == (4.5, 1.0)
    over_goal = patched({"movers[0].path": [[9.0, 1.0], [9.0, 5.0]]})  # ends on robots[0]'s goal
    assert world_from_dict(over_goal).movers[0].path[1] == (9.0, 5.0)
    touching = patched({"movers[0].path": [[1.0, 5.75], [1.0, 9.0]]})  # clearance exactly 0 at t = 0
    assert world_from_dict(touching).movers[0].distance((1.0, 5.0), 0.0) == 0.25


def test_a_goal_may_be_another_robots_start():
    swap = patched({"robots[1]": {"start": [9.0, 5.0], "goal": [1.0, 5.0]}})
    assert [a.goal.position for a in world_from_dict(swap).robots] == [(9.0, 5.0), (1.0, 5.0)]


# --- malformed files: one exact line -----------------------------------------------------------------

RADII = "the sum of the radii"


@pytest.mark.parametrize(("changes", "message"), [
    # movers
    ({"movers": {"path": [[1, 1], [2, 2]]}}, "movers: expected an array of tables, got table"),
    ({"movers[0]": 1}, "movers[0]: expected a table, got integer 1"),
    ({"movers[0].path": DELETE}, "movers[0].path: missing required key"),
    ({"movers[0].speed": DELETE}, "movers[0].speed: missing required key"),
    ({"movers[0].speeed": 1}, "movers[0].speeed: unknown key 'speeed' (did you mean 'speed'?)"),
    ({"movers[0].start_offset": 1}, "movers[0].start_offset: unknown key 'start_offset' "
                                    "(did you mean 'start_offset_m'?)"),
    ({"movers[0].polygon": [[0, 0], [1, 0], [0, 1]]}, "movers[0]: expected exactly one of 'polygon' or 'circle'"),
    ({"movers[0].circle": DELETE}, "movers[0]: expected exactly one of 'polygon' or 'circle'"),
    ({"movers[0].speed": -1}, "movers[0].speed: must be > 0, got -1"),
    ({"movers[0].speed": 0}, "movers[0].speed: must be > 0, got 0"),
    ({"movers[0].speed": "fast"}, "movers[0].speed: expected a number, got string 'fast'"),
    ({"movers[0].speed": math.nan}, "movers[0].speed: must be finite, got nan"),
    ({"movers[0].mode": "bounse"}, "movers[0].mode: expected 'bounce' or 'loop', got string 'bounse' "
                                   "(did you mean 'bounce'?)"),
    ({"movers[0].mode": 1}, "movers[0].mode: expected a string, got integer 1"),
    ({"movers[0].start_offset_m": -0.5}, "movers[0].start_offset_m: must be >= 0, got -0.5"),
    ({"movers[0].circle.radius": 0}, "movers[0].circle.radius: must be > 0, got 0"),
    ({"movers[0].circle.center": DELETE}, "movers[0].circle.center: missing required key"),
    ({"movers[0].circle.center": [1]}, "movers[0].circle.center: expected a list of 2 numbers, got 1 items"),
    ({"movers[0].circle": 0.5}, "movers[0].circle: expected a table, got float 0.5"),
    ({"movers[0].path": "x"}, "movers[0].path: expected a list of [x, y] waypoints, got string 'x'"),
    ({"movers[0].path": [[7, 1]]}, "movers[0].path: needs at least 2 distinct waypoints, got 1"),
    ({"movers[0].path": [[7, 1], [7, 1]]}, "movers[0].path: needs at least 2 distinct waypoints, got 1"),
    ({"movers[0].path": []}, "movers[0].path: needs at least 2 distinct waypoints, got 0"),
    ({"movers[1].path": [[2, 8.5], [2, 8.5], [2, 8.5]]}, "movers[1].path: needs at least 2 distinct waypoints, "
                                                         "got 1"),
    ({"movers[0].path": [[7, 1], [7, "a"]]}, "movers[0].path: waypoint 1: expected a list of 2 numbers, "
                                              "item [1] is string 'a'"),
    ({"movers[0].path": [[7, 1], [math.inf, 9]]}, "movers[0].path: waypoint 1: must be finite, item [0] is inf"),
    ({"movers[0].path": [[7, 1], [7, 9.6]]}, "movers[0].path: at waypoint 1 [7, 9.6] the circle is not inside "
                                              "the bounds [0, 0, 10, 10]"),
    ({"movers[0].path": [[0.4, 1], [7, 9]]}, "movers[0].path: at waypoint 0 [0.4, 1] the circle is not inside "
                                              "the bounds [0, 0, 10, 10]"),
    ({"movers[1].path": [[2, 8.5], [9.5, 8.5]]}, "movers[1].path: at waypoint 1 [9.5, 8.5] the polygon is not "
                                                  "inside the bounds [0, 0, 10, 10]"),
    ({"movers[1].polygon": [[0, 0], [1, 1], [2, 2]]}, "movers[1].polygon: zero area (collinear vertices)"),
    ({"movers[1].polygon": [[0, 0], [1, 0]]}, "movers[1].polygon: needs at least 3 distinct vertices, got 2"),
    ({"movers[1].polygon": [[0, 0], [1, 1], [1, 0], [0, 1]]}, "movers[1].polygon: self-intersecting "
                                                               "(Self-intersection[0.5 0.5])"),
    ({"movers[0].path": [[1.0, 5.6], [1.0, 9.0]]}, "movers[0]: at t = 0 (at [1, 5.6]) it overlaps the robot at "
                                                    "robots[0].start [1, 5] (clearance -0.15 m < 0)"),
    ({"movers[0].path": [[1.0, 9.0], [1.0, 5.6]], "movers[0].start_offset_m": 3.4},  # offset: at the far end
     "movers[0]: at t = 0 (at [1, 5.6]) it overlaps the robot at robots[0].start [1, 5] (clearance -0.15 m < 0)"),
    ({"movers[1].path": [[9.0, 7.0], [9.0, 8.0]]}, "movers[1]: at t = 0 (at [9, 7]) it overlaps the robot at "
                                                    "robots[1].start [9, 7] (clearance -0.25 m < 0)"),
    # robots
    ({"robot": {"start": [1, 1]}}, "robot: not allowed with [[robots]] (a world has [robot] + [goal], or "
                                   "[[robots]], each with its own start and goal)"),
    ({"goal": {"position": [1, 1]}}, "goal: not allowed with [[robots]] (a world has [robot] + [goal], or "
                                     "[[robots]], each with its own start and goal)"),
    ({"robots": DELETE}, "robot: missing required key (a world has [robot] + [goal], or [[robots]])"),
    ({"robots": []}, "robots: expected at least one [[robots]] table, got an empty array"),
    ({"robots": {"start": [1, 5], "goal": [9, 5]}}, "robots: expected an array of tables, got table"),
    ({"robots[1]": "r2"}, "robots[1]: expected a table, got string 'r2'"),
    ({"robots[1].goal": DELETE}, "robots[1].goal: missing required key"),
    ({"robots[0].start": DELETE}, "robots[0].start: missing required key"),
    ({"robots[0].tolerance": 0.2}, "robots[0].tolerance: unknown key 'tolerance' (did you mean 'goal_tolerance'?)"),
    ({"robots[0].controler": "apf"}, "robots[0].controler: unknown key 'controler' (did you mean 'controller'?)"),
    ({"robots[0].radius": -1}, "robots[0].radius: must be > 0, got -1"),
    ({"robots[1].goal_tolerance": 0}, "robots[1].goal_tolerance: must be > 0, got 0"),
    ({"robots[1].goal": [1, 7, 0]}, "robots[1].goal: expected a list of 2 numbers, got 3 items"),
    ({"robots[0].controller": 3}, "robots[0].controller: expected a string, got integer 3"),
    ({"robots[1].start": [4.5, 2.0]}, "robots[1].start: inside obstacles[0]"),
    ({"robots[1].start": [5.1, 2.0]}, "robots[1].start: too close to obstacles[0] (clearance -0.15 m < 0)"),
    ({"robots[1].goal": [9.9, 7.0]}, "robots[1].goal: outside the bounds [0, 0, 10, 10] (the robot disc of "
                                     "radius 0.25 m must fit; clearance to the border -0.15 m < 0)"),
    ({"robots[1].radius": 0.6, "robots[1].start": [9.5, 7.0]},  # each robot is placed with its own radius
     "robots[1].start: outside the bounds [0, 0, 10, 10] (the robot disc of radius 0.6 m must fit; clearance "
     "to the border -0.1 m < 0)"),
    ({"robots[1].start": [1.4, 5.0]}, f"robots[1].start: too close to robots[0].start (0.4 m apart, must be "
                                      f"> 0.5 m, {RADII})"),
    ({"robots[1].start": [1.5, 5.0]}, f"robots[1].start: too close to robots[0].start (0.5 m apart, must be "
                                      f"> 0.5 m, {RADII})"),
    ({"robots[1].radius": 0.3, "robots[1].goal": [9.0, 5.5]},
     f"robots[1].goal: too close to robots[0].goal (0.5 m apart, must be > 0.55 m, {RADII})"),
])
def test_bad_input_is_one_exact_line(changes, message):
    assert error(patched(changes)) == f"w.toml: {message}"


def test_an_unknown_controller_is_named_with_the_registered_ones():
    names = ", ".join(controller_names())
    assert error(patched({"robots[1].controller": "ebpaf"})) == \
        f"w.toml: robots[1].controller: unknown controller 'ebpaf' (did you mean 'ebapf'?); choose from {names}"


def test_a_one_robot_world_names_its_robot_in_mover_errors():
    assert error(one_robot(**{"movers[0].path": [[1.0, 5.6], [1.0, 9.0]]})) == \
        "w.toml: movers[0]: at t = 0 (at [1, 5.6]) it overlaps the robot at robot.start [1, 5] " \
        "(clearance -0.15 m < 0)"


def test_a_third_robot_is_checked_against_both_others():
    data = patched({})
    data["robots"].append({"start": [9.0, 7.2], "goal": [5.0, 9.0]})
    assert error(data) == f"w.toml: robots[2].start: too close to robots[1].start (0.2 m apart, must be > 0.5 m, " \
                          f"{RADII})"


def test_errors_from_a_file_name_the_file(tmp_path):
    text = (WORLDS / "mover_corridor.toml").read_text().replace("speed = 0.5", "speed = -1")
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(WorldError) as info:
        load_world(path)
    assert str(info.value) == f"{path}: movers[0].speed: must be > 0, got -1"


# --- kinematics: exact positions at chosen times -----------------------------------------------------


@pytest.mark.parametrize(("t", "expected"), [
    (0.0, (1.0, 1.0)), (2.0, (2.0, 1.0)), (8.0, (5.0, 1.0)),    # out: arc 0.5 t along a 4 m segment
    (10.0, (4.0, 1.0)), (14.0, (2.0, 1.0)), (16.0, (1.0, 1.0)),  # back from the end, home at 2L / v
    (18.0, (2.0, 1.0)), (40.0, (5.0, 1.0)),                      # the next round trips repeat it
])
def test_bounce_on_one_segment(t, expected):
    mover = MoverSpec(path=((1.0, 1.0), (5.0, 1.0)), speed_mps=0.5)
    assert mover.length_m == 4.0
    assert mover.position(t) == expected


MULTI = ((0.0, 0.0), (3.0, 4.0), (3.0, 10.0))  # legs of 5 m and 6 m: L = 11


@pytest.mark.parametrize(("t", "expected"), [
    (0.0, (0.0, 0.0)), (2.5, (1.5, 2.0)), (5.0, (3.0, 4.0)), (8.0, (3.0, 7.0)), (11.0, (3.0, 10.0)),
    (14.0, (3.0, 7.0)), (19.5, (1.5, 2.0)), (22.0, (0.0, 0.0)), (24.5, (1.5, 2.0)),
])
def test_bounce_on_a_multi_segment_path(t, expected):
    mover = MoverSpec(path=MULTI, speed_mps=1.0)
    assert mover.length_m == 11.0
    assert mover.position(t) == expected


LOOP = ((0.0, 0.0), (4.0, 0.0), (4.0, 3.0))  # closed back to (0, 0): legs 4, 3, 5; L = 12


@pytest.mark.parametrize(("t", "expected"), [
    (0.0, (0.0, 0.0)), (1.0, (2.0, 0.0)), (2.75, (4.0, 1.5)), (4.75, (2.0, 1.5)),  # the closing leg's midpoint
    (6.0, (0.0, 0.0)), (6.5, (1.0, 0.0)), (7.0, (2.0, 0.0)),                       # round again, never reversed
])
def test_loop_runs_round_the_closed_path(t, expected):
    mover = MoverSpec(path=LOOP, speed_mps=2.0, mode="loop")
    assert mover.waypoints == (*LOOP, (0.0, 0.0))
    assert mover.length_m == 12.0
    assert mover.position(t) == expected


def test_loop_and_bounce_differ_after_the_last_waypoint():
    loop = MoverSpec(path=LOOP, speed_mps=1.0, mode="loop")
    bounce = MoverSpec(path=LOOP, speed_mps=1.0, mode="bounce")  # L = 7, back along the 3 m leg
    assert loop.position(9.5) == (2.0, 1.5)
    assert bounce.position(9.5) == (4.0, 0.5)


@pytest.mark.parametrize(("offset", "t", "expected"), [
    (3.0, 0.0, (4.0, 1.0)), (3.0, 2.0, (5.0, 1.0)), (3.0, 4.0, (4.0, 1.0)),  # starts 3 m along, going out
    (5.0, 0.0, (4.0, 1.0)), (5.0, 2.0, (3.0, 1.0)),                          # 5 m: already on its way back
    (19.0, 0.0, (4.0, 1.0)),                                                 # folded: 19 = 2 * 8 + 3
])
def test_start_offset_on_a_bounce(offset, t, expected):
    mover = MoverSpec(path=((1.0, 1.0), (5.0, 1.0)), speed_mps=0.5, start_offset_m=offset)
    assert mover.position(t) == expected


def test_start_offset_on_a_loop_wraps():
    mover = MoverSpec(path=LOOP, speed_mps=2.0, mode="loop", start_offset_m=25.0)  # 25 = 2 * 12 + 1
    assert mover.position(0.0) == (1.0, 0.0)
    assert mover.position(2.25) == (4.0, 1.5)


def test_loaded_mover_moves_as_written():
    world = world_from_dict(patched({"movers[0].start_offset_m": 1.0}))
    disc, box = world.movers
    assert [disc.position(t) for t in (0.0, 2.0, 14.0, 18.0, 30.0, 32.0)] == \
        [(7.0, 2.0), (7.0, 3.0), (7.0, 9.0), (7.0, 7.0), (7.0, 1.0), (7.0, 2.0)]  # L = 8: arc 1 + 0.5 t, folded
    assert [box.position(t) for t in (0.0, 0.5, 1.0, 1.5, 2.0)] == \
        [(2.0, 8.5), (2.5, 8.5), (3.0, 8.5), (2.5, 8.5), (2.0, 8.5)]  # loop of a 1 m leg closed back


def test_shape_at_a_time():
    world = world_from_dict(BASE)
    disc, box = world.movers
    assert disc.distance((7.0, 4.0), 0.0) == 2.5  # the disc at (7, 1), radius 0.5
    assert disc.distance((7.0, 1.2), 0.0) == 0.0  # inside
    assert disc.distance((7.0, 4.0), 6.0) == 0.0  # at t = 6 it is at (7, 4)
    assert box.distance((2.5, 5.5), 0.0) == 2.5  # below the box spanning y in [8, 9]
    assert box.distance((3.5, 8.5), 0.5) == 0.0  # its right edge at x = 3.5 at t = 0.5
    assert shapely.Polygon(box.outline((2.5, 8.5))).bounds == (1.5, 8.0, 3.5, 9.0)
    assert box.polygon((2.5, 8.5)).area == 2.0
    assert (disc.extent_m, box.extent_m) == (0.5, math.hypot(1.0, 0.5))


# --- round trips -------------------------------------------------------------------------------------


def round_trip(world):
    again = world_from_dict(tomllib.loads(world.to_toml()), source=world.source)
    assert again == world
    assert again.to_toml() == world.to_toml()
    return again


def test_round_trip_of_robots_and_movers():
    data = patched({"robots[1].controller": "ebapf_plus", "robots[1].radius": 0.3, "robots[1].goal_tolerance": 0.2,
                    "movers[0].start_offset_m": 2.5, "movers[1].polygon": [[0, 0], [1, 0], [0.3, 0.7]]})
    text = world_from_dict(data).to_toml()
    assert "[robot]" not in text and "[goal]" not in text and text.count("[[robots]]") == 2
    assert text.count("[[movers]]") == 2 and 'controller = "ebapf_plus"' in text
    round_trip(world_from_dict(data))


def test_round_trip_of_a_one_robot_world_with_movers():
    world = world_from_dict(one_robot())
    text = world.to_toml()
    assert "[robot]" in text and "[[robots]]" not in text
    round_trip(world)


def test_a_written_polygon_mover_is_not_recentred():
    triangle = world_from_dict(patched({"movers[1].polygon": [[0, 0], [1, 0], [0.3, 0.7]]})).movers[1]
    again = world_from_dict(patched({"movers[1].polygon": [list(v) for v in triangle.vertices]})).movers[1]
    assert again.vertices == triangle.vertices  # bit for bit: its centroid is within EPS_M of the origin


DYNAMIC = ["mover_corridor", "mover_doorway", "robots_swap", "robots_junction", "paper_complex_people"]


@pytest.mark.parametrize("stem", DYNAMIC)
def test_shipped_dynamic_world(stem):
    world = load_world(WORLDS / f"{stem}.toml")
    assert world.dynamic and world.description
    round_trip(world)
    assert all(a.robot.radius_m == 0.25 for a in world.agents)
    for mover in world.movers:  # people-like, slower than every robot
        assert mover.kind == "circle" and 0.25 <= mover.radius_m <= 0.3 and 0.4 <= mover.speed_mps <= 0.8
        assert all(mover.speed_mps < a.robot.max_speed_mps for a in world.agents)


def test_shipped_dynamic_worlds_hold_what_they_say():
    movers = {stem: load_world(WORLDS / f"{stem}.toml") for stem in DYNAMIC}
    assert [len(movers[s].movers) for s in DYNAMIC[:2]] == [1, 1]
    swap = movers["robots_swap"]
    assert len(swap.robots) == 2 and not swap.movers
    a, b = swap.robots
    mirror = 2 * 10.0  # about the wall at x = 10
    assert a.robot.start == (mirror - b.robot.start[0], b.robot.start[1]) == b.goal.position
    assert a.goal.position == (mirror - b.goal.position[0], b.goal.position[1]) == b.robot.start
    junction = movers["robots_junction"]
    assert len(junction.robots) == 4
    for agent in junction.robots:  # each goes to the opposite arm: its goal is its start mirrored through (10, 10)
        assert agent.goal.position == (20.0 - agent.robot.start[0], 20.0 - agent.robot.start[1])
    people = movers["paper_complex_people"]
    paper = load_world(WORLDS / "paper_complex.toml")
    assert dataclasses.replace(people, name=paper.name, description=paper.description, movers=(),
                               source=paper.source) == paper  # the paper's static world, exactly
    assert 3 <= len(people.movers) <= 5 and {m.mode for m in people.movers} == {"bounce", "loop"}
    route = shapely.LineString([people.robot.start, people.goal.position])
    assert all(shapely.LineString(m.waypoints).intersects(route) for m in people.movers)


def test_the_readme_example_loads():
    readme = (WORLDS.parent / "README.md").read_text(encoding="utf-8")
    section = readme.split("### Moving obstacles and several robots", 1)[1]
    block = section.split("```toml\n", 1)[1].split("```", 1)[0]
    world = world_from_dict(tomllib.loads('name = "readme"\nbounds = [0.0, 0.0, 20.0, 20.0]\n' + block))
    assert world.movers == (MoverSpec(path=((6.0, 4.0), (6.0, 16.0)), speed_mps=0.6, radius_m=0.3),)
    assert [(a.robot.start, a.goal.position, a.controller) for a in world.robots] == \
        [((2.0, 10.0), (18.0, 10.0), "ebapf"), ((18.0, 10.0), (2.0, 10.0), None)]


def test_a_mover_too_fast_for_the_substep_is_refused_before_anything_runs():
    """A mover that jumps further than a robot's radius per substep would pass through it (no contact)."""
    from ebapf_sim import Episode
    from ebapf_sim.controllers import ParamError

    w = world_from_dict(patched({"movers[0].speed": 20.0}), source="w.toml")  # 0.5 m a substep, radius 0.25 m
    with pytest.raises(ParamError, match=r"dt_s/substeps too large: 0\.05 s / 2 lets movers\[0\] of w\.toml "
                                         r"\(speed = 20 m/s\) move more than a robot's radius \(0\.25 m\) per substep"):
        Episode(w, "ebapf")
    assert Episode(w, "ebapf", params={"substeps": 10}).sim_params.substeps == 10  # 0.1 m a substep
