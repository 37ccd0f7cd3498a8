"""World files: loading, strict validation (one clear line per problem), geometry helpers, round-trips."""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import pickle
import re
import tomllib
from pathlib import Path

import numpy as np
import pytest

from ebapf_sim.world import (
    CIRCLE_SEGMENTS,
    GoalSpec,
    ObstacleSpec,
    RobotSpec,
    SensorSpec,
    WorldError,
    WorldSpec,
    load_world,
    world_from_dict,
)

REPO_WORLDS = sorted(Path(__file__).parent.parent.glob("worlds/*.toml"))

# 10 x 10 m; obstacles[0] is a 1 x 4 m block standing on the floor, obstacles[1] a disc at (5, 7).
BASE = {
    "name": "base",
    "bounds": [0.0, 0.0, 10.0, 10.0],
    "robot": {"start": [1.0, 5.0], "radius": 0.25},
    "goal": {"position": [9.0, 5.0]},
    "obstacles": [
        {"polygon": [[4.0, 0.0], [5.0, 0.0], [5.0, 4.0], [4.0, 4.0]]},
        {"circle": {"center": [5.0, 7.0], "radius": 0.5}},
    ],
}

DELETE = object()


def toml_value(value) -> str:
    """A tiny TOML writer for the tests: everything inline, so tables need no headers."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float) and not math.isfinite(value):
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf")
    if isinstance(value, int | float):
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} = {toml_value(v)}" for k, v in value.items()) + "}"
    raise TypeError(value)


def dumps(data: dict) -> str:
    return "".join(f"{k} = {toml_value(v)}\n" for k, v in data.items())


def patched(changes: dict) -> dict:
    """BASE with ``{"robot.radius": 0.3, "obstacles[1].circle.radius": DELETE, ...}`` applied."""
    data = copy.deepcopy(BASE)
    for path, value in changes.items():
        *parents, last = re.findall(r"[^.\[\]]+", path)
        node = data
        for part in parents:
            node = node[int(part)] if part.isdigit() else node[part]
        if value is DELETE:
            del node[last]
        else:
            node[last] = value
    return data


def write(tmp_path: Path, text: str, name: str = "w.toml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def load_error(path: Path) -> WorldError:
    with pytest.raises(WorldError) as info:
        load_world(path)
    return info.value


def assert_error(tmp_path: Path, changes: dict, key: str, fragment: str) -> WorldError:
    path = write(tmp_path, dumps(patched(changes)))
    err = load_error(path)
    text = str(err)
    assert text.startswith(f"{path}: {key}: "), text
    assert fragment in text, text
    assert "\n" not in text
    assert (err.source, err.key) == (str(path), key)
    return err


# --- valid files -------------------------------------------------------------------------------------


def test_minimal_file_loads_with_defaults(tmp_path):
    path = write(tmp_path, 'name = "m"\nbounds = [0, 0, 4, 3]\n[robot]\nstart = [1, 1]\n'
                           "[goal]\nposition = [3, 2]\n")
    world = load_world(path)
    assert world == WorldSpec(name="m", bounds=(0.0, 0.0, 4.0, 3.0), robot=RobotSpec(start=(1.0, 1.0)),
                              goal=GoalSpec(position=(3.0, 2.0)), source=str(path))
    assert world.sensor == SensorSpec()
    assert world.obstacles == ()
    assert world.controller == ()
    assert (world.width, world.height) == (4.0, 3.0)
    assert all(isinstance(v, float) for v in world.bounds + world.robot.start)  # ints accepted as floats


DESIGN_EXAMPLE = """
name = "paper-wall-gap"                 # required, unique
description = "Experiment 2 of the paper: symmetric wall with a gap"
bounds = [0.0, 0.0, 20.0, 20.0]

[robot]
start = [2.0, 10.0]
radius = 0.25
mass = 2
max_speed = 1.5
max_force = 12.0
heading_deg = -90

[sensor]
rays = 72
range = 4.0
fov_deg = 270.0
noise_std = 0.01

[goal]
position = [18.0, 10.0]
tolerance = 0.3

[[obstacles]]
polygon = [[9.5, 0.0], [10.5, 0.0], [10.5, 9.4], [9.5, 9.4]]

[[obstacles]]
circle = { center = [6.0, 10.0], radius = 0.5 }

[controller]
sigma_deg = 30
kr = 2.0
name = "x"
adaptive = true
"""


def test_full_file_loads(tmp_path):
    world = load_world(write(tmp_path, DESIGN_EXAMPLE))
    assert world.name == "paper-wall-gap"
    assert world.description.startswith("Experiment 2")
    assert world.robot == RobotSpec(start=(2.0, 10.0), radius_m=0.25, mass_kg=2.0, max_speed_mps=1.5,
                                    max_force_n=12.0, heading_deg=-90.0)
    assert world.sensor == SensorSpec(rays=72, range_m=4.0, fov_deg=270.0, noise_std_m=0.01)
    assert world.goal == GoalSpec(position=(18.0, 10.0), tolerance_m=0.3)
    assert [o.kind for o in world.obstacles] == ["polygon", "circle"]
    assert world.controller == (("adaptive", True), ("kr", 2.0), ("name", "x"), ("sigma_deg", 30))
    assert world.controller_params() == {"adaptive": True, "kr": 2.0, "name": "x", "sigma_deg": 30}
    hash(world)
    assert pickle.loads(pickle.dumps(world)) == world


def test_to_toml_round_trips(tmp_path):
    data = patched({"description": 'quotes " \\ and\nnewline, ünïcode, tab\t', "controller":
                    {"kr": 2.5, "n": 3, "mode": "fast", "on": False, "tiny": 1e-300}})
    data["obstacles"].append({"polygon": [[7, 1], [7, 3], [8, 2]]})  # clockwise: normalised to CCW
    world = world_from_dict(data, source="mem")
    path = write(tmp_path, world.to_toml())
    again = load_world(path)
    assert again.source == str(path)
    assert dataclasses.replace(again, source="mem") == world
    assert again.obstacles[1].kind == "circle"
    assert load_world(write(tmp_path, again.to_toml(), "again.toml")).to_toml() == world.to_toml()


def test_polygon_orientation_is_normalised_to_ccw_without_moving_vertices():
    world = world_from_dict(patched({"obstacles[0].polygon": [[4, 0], [4, 4], [5, 4], [5, 0]]}))
    assert world.obstacles[0].vertices == ((4.0, 0.0), (5.0, 0.0), (5.0, 4.0), (4.0, 4.0))
    assert world.obstacle_polygons()[0].exterior.is_ccw


def test_repeated_consecutive_and_closing_vertices_are_dropped():
    square = [[4, 0], [4, 0], [5, 0], [5, 4], [5, 4], [4, 4], [4, 0]]
    world = world_from_dict(patched({"obstacles[0].polygon": square}))
    assert world.obstacles[0].vertices == ((4.0, 0.0), (5.0, 0.0), (5.0, 4.0), (4.0, 4.0))


def test_concave_u_shape_is_kept_as_drawn(tmp_path):
    u_shape = [[3, 3], [7, 3], [7, 7], [6, 7], [6, 4], [4, 4], [4, 7], [3, 7]]  # opening upwards, CCW
    world = world_from_dict(patched({"obstacles": [{"polygon": u_shape}], "goal.position": [5, 9]}))
    (obstacle,) = world.obstacles
    assert obstacle.vertices == tuple((float(x), float(y)) for x, y in u_shape)
    assert obstacle.kind == "polygon"
    assert world.obstacle_polygons()[0].area == pytest.approx(4 * 4 - 2 * 3)  # not the hull's 16
    assert world.clearance((5, 5)) == pytest.approx(1 - 0.25)  # inside the cup: free
    assert world.clearance((6.5, 5)) == pytest.approx(-(0.5 + 0.25))  # inside the wall of the U


def test_circle_shorthand_gives_regular_polygon():
    world = world_from_dict(patched({}))
    circle = world.obstacles[1]
    assert circle.kind == "circle"
    assert len(circle.vertices) == CIRCLE_SEGMENTS == 32
    radii = np.linalg.norm(np.asarray(circle.vertices) - [5.0, 7.0], axis=1)
    np.testing.assert_allclose(radii, 0.5, rtol=0, atol=1e-12)
    assert world.obstacle_polygons()[1].exterior.is_ccw


def test_edges_are_obstacle_edges_then_border():
    world = world_from_dict(patched({}))
    edges = world.edges()
    assert edges.dtype == np.float64
    assert edges.shape == (4 + 32 + 4, 2, 2)
    np.testing.assert_array_equal(edges[:4], [[[4, 0], [5, 0]], [[5, 0], [5, 4]], [[5, 4], [4, 4]],
                                              [[4, 4], [4, 0]]])
    np.testing.assert_array_equal(edges[-4:], [[[0, 0], [10, 0]], [[10, 0], [10, 10]],
                                               [[10, 10], [0, 10]], [[0, 10], [0, 0]]])
    edges[0] = 99.0  # a copy: the world is unaffected
    assert world.edges()[0, 0, 0] == 4.0
    empty = world_from_dict(patched({"obstacles": []}))
    assert empty.edges().shape == (4, 2, 2)
    assert empty.obstacle_polygons() == []


@pytest.mark.parametrize(("point", "expected"), [
    ((3.0, 2.0), 1.0 - 0.25),      # 1 m left of the block's side
    ((4.5, 5.0), 1.0 - 0.25),      # 1 m above the block's top
    ((1.0, 5.0), 1.0 - 0.25),      # 1 m from the left border
    ((2.0, 1.0), 1.0 - 0.25),      # 1 m from the floor, 2 m from the block
    ((4.5, 2.0), -(0.5 + 0.25)),   # inside the block, 0.5 m from its sides
    ((5.0, 2.0), -0.25),           # on its boundary
    ((5.0, 8.5), 1.0 - 0.25),      # 1 m above the disc (a vertex sits at its top)
    ((-1.0, 5.0), -(1.0 + 0.25)),  # outside the bounds
])
def test_clearance_analytic(point, expected):
    world = world_from_dict(patched({}))
    assert world.clearance(point) == pytest.approx(expected)
    assert world.clearance(np.asarray(point)) == pytest.approx(expected)


def test_world_error_is_one_line_value_error_and_picklable():
    err = WorldError("w.toml", "robot.start", "bad\nthing")
    assert isinstance(err, ValueError)
    assert str(err) == "w.toml: robot.start: bad thing"
    assert str(pickle.loads(pickle.dumps(err))) == str(err)


def test_world_from_dict_names_its_source():
    with pytest.raises(WorldError, match=r"^gen-7: name: missing required key$"):
        world_from_dict(patched({"name": DELETE}), source="gen-7")


if REPO_WORLDS:  # an empty parameter set would be reported as a skip; with no worlds there are no cases

    @pytest.mark.parametrize("path", REPO_WORLDS, ids=[p.name for p in REPO_WORLDS])
    def test_repo_world_loads(path):
        world = load_world(path)
        assert world.source == str(path)
        again = world_from_dict(tomllib.loads(world.to_toml()), source=world.source)
        assert again == world


def test_repo_world_names_are_unique():
    names = [load_world(p).name for p in REPO_WORLDS]
    assert len(names) == len(set(names)), names


# --- malformed files: one WorldError, one line, naming the file and the key ---------------------------


@pytest.mark.parametrize(("changes", "key", "fragment"), [
    ({"nmae": "x"}, "nmae", "unknown key 'nmae' (did you mean 'name'?)"),
    ({"robot.radius_m": 0.3}, "robot.radius_m", "unknown key 'radius_m' (did you mean 'radius'?)"),
    ({"sensor": {"range_m": 3}}, "sensor.range_m", "unknown key 'range_m' (did you mean 'range'?)"),
    ({"goal.tolerance_m": 0.3}, "goal.tolerance_m", "unknown key 'tolerance_m' (did you mean 'tolerance'?)"),
    ({"obstacles[0].polygn": [[1, 1]]}, "obstacles[0].polygn", "(did you mean 'polygon'?)"),
    ({"obstacles[1].circle.centre": [1, 1]}, "obstacles[1].circle.centre", "(did you mean 'center'?)"),
    ({"robot.colour": "red"}, "robot.colour", "unknown key 'colour'"),
])
def test_unknown_key(tmp_path, changes, key, fragment):
    err = assert_error(tmp_path, changes, key, fragment)
    if "colour" in key:
        assert "did you mean" not in str(err)


@pytest.mark.parametrize("key", ["name", "bounds", "robot", "robot.start", "goal", "goal.position",
                                 "obstacles[1].circle.radius", "obstacles[1].circle.center"])
def test_missing_required_key(tmp_path, key):
    assert_error(tmp_path, {key: DELETE}, key, "missing required key")


@pytest.mark.parametrize(("changes", "key", "fragment"), [
    ({"name": 3}, "name", "expected a string, got integer 3"),
    ({"description": ["a"]}, "description", "expected a string, got array"),
    ({"robot.radius": "big"}, "robot.radius", "expected a number, got string 'big'"),
    ({"robot.mass": True}, "robot.mass", "expected a number, got boolean true"),
    ({"robot": 5}, "robot", "expected a table, got integer 5"),
    ({"sensor": [1]}, "sensor", "expected a table, got array"),
    ({"robot.start": [1.0, 2.0, 3.0]}, "robot.start", "expected a list of 2 numbers, got 3 items"),
    ({"robot.start": 1.0}, "robot.start", "expected a list of 2 numbers, got float 1.0"),
    ({"goal.position": [1.0, "2"]}, "goal.position", "expected a list of 2 numbers, item [1] is string"),
    ({"bounds": [0, 0, 10]}, "bounds", "expected a list of 4 numbers, got 3 items"),
    ({"sensor": {"rays": True}}, "sensor.rays", "expected an integer, got boolean true"),
    ({"sensor": {"rays": 36.0}}, "sensor.rays", "expected an integer, got float 36.0"),
    ({"obstacles": {"polygon": [[1, 1], [2, 1], [2, 2]]}}, "obstacles", "expected an array of tables"),
    ({"obstacles": [1]}, "obstacles[0]", "expected a table, got integer 1"),
    ({"obstacles[0].polygon": "square"}, "obstacles[0].polygon", "expected a list of [x, y] vertices"),
    ({"obstacles[1].circle": [5, 7, 0.5]}, "obstacles[1].circle", "expected a table, got array"),
    ({"controller": {"kr": [1, 2]}}, "controller.kr", "expected a string, number or boolean, got array"),
    ({"controller": 2}, "controller", "expected a table, got integer 2"),
])
def test_wrong_type(tmp_path, changes, key, fragment):
    assert_error(tmp_path, changes, key, fragment)


@pytest.mark.parametrize(("changes", "key"), [
    ({"robot.start": [math.nan, 5.0]}, "robot.start"),
    ({"bounds": [0.0, 0.0, math.inf, 10.0]}, "bounds"),
    ({"robot.radius": math.inf}, "robot.radius"),
    ({"robot.heading_deg": math.nan}, "robot.heading_deg"),
    ({"goal.tolerance": -math.inf}, "goal.tolerance"),
    ({"sensor": {"noise_std": math.nan}}, "sensor.noise_std"),
    ({"obstacles[0].polygon": [[4, 0], [5, 0], [5, math.nan]]}, "obstacles[0].polygon"),
    ({"obstacles[1].circle.radius": math.inf}, "obstacles[1].circle.radius"),
    ({"controller": {"kr": math.nan}}, "controller.kr"),
    ({"robot.mass": 10**400}, "robot.mass"),  # TOML integers are unbounded in tomllib
    ({"goal.position": [1.0, -(10**400)]}, "goal.position"),
])
def test_non_finite(tmp_path, changes, key):
    assert_error(tmp_path, changes, key, "must be finite")


@pytest.mark.parametrize(("changes", "key", "fragment"), [
    ({"robot.radius": 0.0}, "robot.radius", "must be > 0"),
    ({"robot.mass": -1.0}, "robot.mass", "must be > 0"),
    ({"robot.max_speed": 0}, "robot.max_speed", "must be > 0"),
    ({"robot.max_force": -2.0}, "robot.max_force", "must be > 0"),
    ({"sensor": {"range": 0.0}}, "sensor.range", "must be > 0"),
    ({"goal.tolerance": 0.0}, "goal.tolerance", "must be > 0"),
    ({"obstacles[1].circle.radius": 0.0}, "obstacles[1].circle.radius", "must be > 0"),
    ({"sensor": {"noise_std": -0.1}}, "sensor.noise_std", "must be >= 0"),
    ({"sensor": {"rays": 0}}, "sensor.rays", "must be >= 1"),
    ({"sensor": {"fov_deg": 0.0}}, "sensor.fov_deg", "must be in (0, 360]"),
    ({"sensor": {"fov_deg": 361.0}}, "sensor.fov_deg", "must be in (0, 360]"),
])
def test_out_of_range_sizes(tmp_path, changes, key, fragment):
    assert_error(tmp_path, changes, key, fragment)


@pytest.mark.parametrize(("bounds", "fragment"), [
    ([10.0, 0.0, 0.0, 10.0], "xmax must be > xmin"),
    ([0.0, 0.0, 0.0, 10.0], "xmax must be > xmin"),
    ([0.0, 10.0, 10.0, 0.0], "ymax must be > ymin"),
])
def test_inverted_or_empty_bounds(tmp_path, bounds, fragment):
    assert_error(tmp_path, {"bounds": bounds}, "bounds", fragment)


@pytest.mark.parametrize(("polygon", "fragment"), [
    ([[4, 0], [5, 0]], "needs at least 3 distinct vertices, got 2"),
    ([[4, 0], [5, 0], [5, 0], [4, 0]], "needs at least 3 distinct vertices, got 2"),  # after dropping repeats
    ([[4, 0], [5, 0, 1], [5, 4]], "vertex 1: expected a list of 2 numbers, got 3 items"),
    ([[4, 0], 5, [5, 4]], "vertex 1: expected a list of 2 numbers, got integer 5"),
    ([[4, 0], [5, 1], [5, 0], [4, 1]], "self-intersecting"),  # a bow tie
    ([[4, 0], [5, 1], [6, 2]], "zero area"),
    ([[4, 0], [5, 0], [6, 0], [7, 0]], "zero area"),
    ([[4, 0], [5, 0], [5, 11], [4, 4]], "vertex 2 [5, 11] is outside the bounds [0, 0, 10, 10]"),
])
def test_bad_polygon(tmp_path, polygon, fragment):
    assert_error(tmp_path, {"obstacles[0].polygon": polygon}, "obstacles[0].polygon", fragment)


@pytest.mark.parametrize(("obstacle", "key", "fragment"), [
    ({}, "obstacles[0]", "expected exactly one of 'polygon' or 'circle'"),
    ({"polygon": [[4, 0], [5, 0], [5, 4]], "circle": {"center": [5, 7], "radius": 0.5}}, "obstacles[0]",
     "expected exactly one of 'polygon' or 'circle'"),
    ({"circle": {"center": [9.8, 5.0], "radius": 0.5}}, "obstacles[0].circle", "outside the bounds"),
    ({"polygon": [[4, 0], [5, 0], [5, 4]], "kind": "blob"}, "obstacles[0].kind", "expected 'polygon' or"),
    ({"polygon": [[4, 0], [5, 0], [5, 4]], "kind": "circle"}, "obstacles[0].kind", "regular polygon"),
    ({"circle": {"center": [5, 7], "radius": 0.5}, "kind": "circle"}, "obstacles[0].kind", "only allowed"),
])
def test_bad_obstacle_entry(tmp_path, obstacle, key, fragment):
    assert_error(tmp_path, {"obstacles": [obstacle]}, key, fragment)


@pytest.mark.parametrize(("changes", "key", "fragment"), [
    ({"robot.start": [-1.0, 5.0]}, "robot.start", "outside the bounds [0, 0, 10, 10]"),
    ({"robot.start": [0.2, 5.0]}, "robot.start", "outside the bounds"),  # the disc does not fit
    ({"goal.position": [9.0, 10.5]}, "goal.position", "outside the bounds"),
    ({"goal.position": [9.0, 9.9]}, "goal.position", "outside the bounds"),
    ({"robot.start": [4.5, 2.0]}, "robot.start", "inside obstacles[0]"),
    ({"robot.start": [5.0, 7.0]}, "robot.start", "inside obstacles[1]"),
    ({"goal.position": [5.1, 6.9]}, "goal.position", "inside obstacles[1]"),
    ({"robot.start": [5.7, 7.0]}, "robot.start", "too close to obstacles[1] (clearance -0.05 m < 0)"),
    ({"goal.position": [4.5, 4.1]}, "goal.position", "too close to obstacles[0] (clearance -0.15 m < 0)"),
    ({"robot.start": [5.0, 2.0]}, "robot.start", "too close to obstacles[0] (clearance -0.25 m < 0)"),
])
def test_bad_start_or_goal(tmp_path, changes, key, fragment):
    assert_error(tmp_path, changes, key, fragment)


def test_start_exactly_radius_from_an_obstacle_is_fine():
    world = world_from_dict(patched({"robot.start": [3.75, 2.0]}))
    assert world.clearance(world.robot.start) == pytest.approx(0.0)


@pytest.mark.parametrize("name", ["", "   "])
def test_empty_name(tmp_path, name):
    assert_error(tmp_path, {"name": name}, "name", "must be a non-empty string")


def test_invalid_toml(tmp_path):
    path = write(tmp_path, 'name = "x"\nbounds = [0, 0, 10, 10\n[robot]\n')
    text = str(load_error(path))
    assert text.startswith(f"{path}: toml: ")
    assert "line 3" in text
    assert "column" in text
    assert "\n" not in text


@pytest.mark.parametrize("text", ["", "  \n\t\n", "# just a comment\n\n# another\n"])
def test_empty_file(tmp_path, text):
    path = write(tmp_path, text)
    assert str(load_error(path)) == f"{path}: file: empty world file"


def test_missing_file(tmp_path):
    path = tmp_path / "nope.toml"
    assert str(load_error(path)) == f"{path}: file: no such file"


def test_directory(tmp_path):
    assert str(load_error(tmp_path)) == f"{tmp_path}: file: is a directory"


def test_not_utf8(tmp_path):
    path = tmp_path / "latin1.toml"
    path.write_bytes('name = "café"\n'.encode("latin-1"))
    assert str(load_error(path)) == f"{path}: file: not valid UTF-8 (byte 0xe9 at offset 11)"


def test_dataclasses_are_frozen_and_hashable():
    obstacle = ObstacleSpec(vertices=((0.0, 0.0), (1.0, 0.0), (0.0, 1.0)))
    with pytest.raises(dataclasses.FrozenInstanceError):
        obstacle.kind = "circle"  # type: ignore[misc]
    assert len({obstacle, ObstacleSpec(vertices=obstacle.vertices)}) == 1
    world = world_from_dict(patched({}))
    assert all(isinstance(o.vertices, tuple) and isinstance(o.vertices[0], tuple) for o in world.obstacles)
    assert {world: 1}[world_from_dict(patched({}))] == 1


# --- polygons with holes -------------------------------------------------------------------------------

# A 1 m thick square wall region [1, 9]² enclosing a 6 x 6 m room [2, 8]² (the hole), in a 10 x 10 m world.
SHELL = [[1, 1], [9, 1], [9, 9], [1, 9]]
ROOM = [[2, 2], [2, 8], [8, 8], [8, 2]]  # clockwise, as stored


def walled(holes=(ROOM,), *, start=(5.0, 5.0), goal=(7.0, 7.0), **extra) -> dict:
    obstacle = {"polygon": SHELL, "holes": holes if isinstance(holes, str) else [list(h) for h in holes], **extra}
    return {"name": "room", "bounds": [0.0, 0.0, 10.0, 10.0], "robot": {"start": list(start), "radius": 0.25},
            "goal": {"position": list(goal)}, "obstacles": [obstacle]}


def test_hole_is_stored_clockwise_and_becomes_an_interior():
    ccw_room = [[2, 2], [8, 2], [8, 8], [2, 8]]
    world = world_from_dict(walled([ccw_room]))
    (obstacle,) = world.obstacles
    assert obstacle.vertices == ((1.0, 1.0), (9.0, 1.0), (9.0, 9.0), (1.0, 9.0))
    assert obstacle.holes == (((2.0, 2.0), (2.0, 8.0), (8.0, 8.0), (8.0, 2.0)),)  # reversed, first vertex kept
    assert obstacle.rings == (obstacle.vertices, obstacle.holes[0])
    (poly,) = world.obstacle_polygons()
    assert poly.area == 8 * 8 - 6 * 6
    assert len(poly.interiors) == 1
    assert poly.exterior.is_ccw
    assert not poly.interiors[0].is_ccw


def test_edges_include_every_hole_ring_after_its_outer_ring():
    world = world_from_dict(walled())
    edges = world.edges()
    assert edges.shape == (4 + 4 + 4, 2, 2)
    np.testing.assert_array_equal(edges[4:8], [[[2, 2], [2, 8]], [[2, 8], [8, 8]], [[8, 8], [8, 2]],
                                               [[8, 2], [2, 2]]])
    np.testing.assert_array_equal(edges[8:], [[[0, 0], [10, 0]], [[10, 0], [10, 10]], [[10, 10], [0, 10]],
                                              [[0, 10], [0, 0]]])


@pytest.mark.parametrize(("point", "expected"), [
    ((5.0, 5.0), 3.0 - 0.25),     # the room's centre: 3 m from every wall of the hole
    ((3.0, 5.0), 1.0 - 0.25),     # 1 m from the room's left wall
    ((1.5, 5.0), -(0.5 + 0.25)),  # in the wall region's material
    ((2.0, 5.0), -0.25),          # on the hole's ring
    ((0.5, 5.0), 0.5 - 0.25),     # outside the wall region, 0.5 m from the border and from the shell
])
def test_clearance_inside_and_around_a_hole(point, expected):
    assert world_from_dict(walled()).clearance(point) == pytest.approx(expected)


def test_start_and_goal_may_be_in_a_hole_or_outside_the_shell():
    world = world_from_dict(walled(start=(5.0, 5.0), goal=(0.5, 0.5)))
    assert world.clearance(world.goal.position) == pytest.approx(0.25)


@pytest.mark.parametrize(("changes", "key", "fragment"), [
    ({"start": (1.5, 5.0)}, "robot.start", "inside obstacles[0]"),
    ({"goal": (2.1, 5.0)}, "goal.position", "too close to obstacles[0] (clearance -0.15 m < 0)"),
])
def test_start_or_goal_in_the_material_or_against_a_hole_wall(changes, key, fragment):
    with pytest.raises(WorldError) as info:
        world_from_dict(walled(**changes), source="w")
    assert (info.value.key, info.value.message) == (key, fragment)


def test_holes_round_trip_through_to_toml(tmp_path):
    second = [[8.5, 1.5], [8.5, 1.8], [8.8, 1.8], [8.8, 1.5]]  # a second small hole in the wall material
    world = world_from_dict(walled([ROOM, second]), source="mem")
    text = world.to_toml()
    assert "holes = [\n  [[2.0, 2.0], [2.0, 8.0], [8.0, 8.0], [8.0, 2.0]],\n" in text
    again = load_world(write(tmp_path, text))
    assert dataclasses.replace(again, source="mem") == world
    assert again.obstacles[0].holes == world.obstacles[0].holes


def test_holes_may_touch_each_other_at_a_point():
    left = [[2, 2], [2, 8], [5, 8], [5, 2]]
    right = [[5, 8], [8, 8], [8, 2], [5, 2]]  # shares the segment x = 5: not allowed
    touching = [[5, 8], [8, 8], [8, 5]]       # meets `left` only at (5, 8)
    world = world_from_dict(walled([left, touching], start=(3.0, 5.0)))
    assert len(world.obstacles[0].holes) == 2
    with pytest.raises(WorldError, match=r"obstacles\[0\]\.holes\[1\]: touches holes\[0\] along a segment"):
        world_from_dict(walled([left, right], start=(3.0, 5.0)))


@pytest.mark.parametrize(("holes", "key", "fragment"), [
    ("room", "obstacles[0].holes", "expected a list of rings, got string"),
    ([[[2, 2], [8, 2]]], "obstacles[0].holes[0]", "needs at least 3 distinct vertices, got 2"),
    ([[[2, 2], [8, 8], [8, 2], [2, 8]]], "obstacles[0].holes[0]", "self-intersecting"),
    ([[[2, 2], [3, 3], [4, 4]]], "obstacles[0].holes[0]", "zero area"),
    ([[[2, 2], [2, "8"], [8, 8]]], "obstacles[0].holes[0]", "vertex 1: expected a list of 2 numbers"),
    ([[[0.5, 2], [0.5, 8], [8, 8], [8, 2]]], "obstacles[0].holes[0]", "not inside the polygon"),
    ([[[1, 2], [1, 8], [8, 8], [8, 2]]], "obstacles[0].holes[0]", "touches the outer ring"),
    ([ROOM, [[3, 3], [3, 4], [4, 4], [4, 3]]], "obstacles[0].holes[1]", "overlaps holes[0]"),
    ([ROOM, [[12, 3], [12, 4], [13, 4]]], "obstacles[0].holes[1]", "outside the bounds"),
])
def test_bad_hole(holes, key, fragment):
    with pytest.raises(WorldError) as info:
        world_from_dict(walled(holes, start=(0.5, 0.5), goal=(9.5, 9.5)), source="w.toml")
    text = str(info.value)
    assert text.startswith(f"w.toml: {key}: "), text
    assert fragment in text, text
    assert "\n" not in text


def test_holes_only_with_a_polygon():
    data = walled()
    data["obstacles"].append({"circle": {"center": [0.5, 9.5], "radius": 0.2}, "holes": []})
    with pytest.raises(WorldError, match=r"^w: obstacles\[1\]\.holes: only allowed with 'polygon'$"):
        world_from_dict(data, source="w")


def test_physics_and_sensor_see_the_hole_walls():
    from ebapf_sim.physics import Simulation
    from ebapf_sim.sensors import RangeSensor

    world = world_from_dict(walled())
    sensor = RangeSensor(rays=4, range_m=5.0, fov_deg=360.0, noise_std_m=0.0, edges=world.edges(),
                         bounds=world.bounds)
    scan = sensor.scan(np.array([5.0, 5.0]), 0.0)
    np.testing.assert_allclose(scan.ranges, 3.0)  # the room's walls, not the shell 4 m away
    assert scan.hit.all()
    sim = Simulation(world, dt=0.05, substeps=10)
    for _ in range(200):  # push right for 10 s at up to 1 m/s: the room's wall at x = 8 stops the disc
        sim.step(np.array([10.0, 0.0]))
    assert sim.contacts == 1
    assert 8.0 - 0.25 - 0.02 < sim.position[0] <= 8.0 - 0.25 + 0.02
    assert sim.position[1] == pytest.approx(5.0)


def test_optimal_path_sees_the_room():
    from ebapf_sim.optimal import optimal_length

    assert optimal_length(world_from_dict(walled(start=(3.0, 5.0), goal=(7.0, 5.0)))) == pytest.approx(4.0)
    assert optimal_length(world_from_dict(walled(start=(5.0, 5.0), goal=(0.5, 0.5)))) is None


def test_free_bounds_frame_the_free_space():
    """A wall region whose hole is the only free space (a ROS map's unknown border) frames the hole."""
    from ebapf_sim.world import world_from_dict

    open_world = world_from_dict({"name": "o", "bounds": [0, 0, 10, 10], "robot": {"start": [1, 1]},
                                  "goal": {"position": [9, 9]},
                                  "obstacles": [{"polygon": [[4, 4], [6, 4], [6, 6], [4, 6]]}]})
    assert open_world.free_bounds() == (0.0, 0.0, 10.0, 10.0)
    walled = world_from_dict({"name": "w", "bounds": [0, 0, 10, 10], "robot": {"start": [3, 3]},
                              "goal": {"position": [6, 5]},
                              "obstacles": [{"polygon": [[0, 0], [10, 0], [10, 10], [0, 10]],
                                             "holes": [[[2, 2], [7, 2], [7, 6], [2, 6]]]}]})
    assert walled.free_bounds() == (2.0, 2.0, 7.0, 6.0)
