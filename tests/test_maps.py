"""Grid-map import: MovingAI .map/.scen and ROS map_server .yaml + PGM/PNG to worlds, exactly."""

from __future__ import annotations

import dataclasses
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
import shapely

from ebapf_sim.optimal import optimal_length
from ebapf_sim.world import (
    MapImport,
    WorldError,
    import_map,
    load_world,
    open_world,
    read_grid_map,
)
from ebapf_sim.world.mapfiles import read_scen
from ebapf_sim.world.maps import PAIR_SEPARATION

FIXTURES = Path(__file__).parent / "fixtures"
TINY = FIXTURES / "tiny.map"  # 10 x 8 cells: a walled room (with a pillar T) in the middle, two more blocks
TINY_ROS = FIXTURES / "tiny.yaml"  # 6 x 5 px of 0.5 m at origin (-1, -2): a room with a pillar, unknown around
MAZE = FIXTURES / "maze-32-32-4.map"
ARENA = FIXTURES / "lse_arena.yaml"


def error(call, *args, **kwargs) -> WorldError:
    with pytest.raises(WorldError) as info:
        call(*args, **kwargs)
    assert "\n" not in str(info.value)
    return info.value


def rings_of(world) -> list[tuple]:
    return [(o.vertices, o.holes) for o in world.obstacles]


# --- MovingAI: frames and exact polygons -----------------------------------------------------------------


@pytest.mark.parametrize("path", [TINY, TINY_ROS])
def test_load_world_on_a_grid_map_points_to_open_world(path):
    e = error(load_world, path)
    assert str(e) == f"{path}: file: a grid map, not a world file: open it with ebapf_sim.world.open_world " \
                     "(or import_map, with the map's options)"
    assert open_world(path).name.endswith("_pair0")


def test_movingai_cells_and_frame():
    grid = read_grid_map(TINY)
    assert (grid.rows, grid.cols, grid.cell_m, grid.origin) == (8, 10, 1.0, (0.0, 0.0))
    assert grid.bounds == (0.0, 0.0, 10.0, 8.0)
    assert int(grid.blocked.sum()) == 24
    assert grid.blocked[3, 4]  # the pillar T: column 4, row 3 from the top
    assert grid.cell_centre(4, 3) == (4.5, 4.5)  # covers [4, 5] x [H - 1 - 3, H - 3] = [4, 5] x [4, 5]
    assert grid.cell_of((4.5, 4.5)) == (4, 3)
    assert grid.cell_of((0.0, 0.0)) == (0, 7)
    assert grid.cell_of((10.0, 8.0)) == (9, 0)
    assert grid.cell_of((10.01, 4.0)) is None
    assert read_grid_map(TINY, cell_m=0.5).bounds == (0.0, 0.0, 5.0, 4.0)


def test_start_outside_fills_the_room_and_merges_the_walls():
    result = import_map(TINY, start=(0.5, 0.5), goal=(9.5, 7.5))
    (world,) = result.worlds
    assert world.bounds == (0.0, 0.0, 10.0, 8.0)
    assert rings_of(world) == [
        (((8.0, 0.0), (10.0, 0.0), (10.0, 1.0), (8.0, 1.0)), ()),  # OO on the bottom row
        (((1.0, 2.0), (8.0, 2.0), (8.0, 7.0), (1.0, 7.0)), ()),    # the walled room, filled: one block, 4 vertices
        (((9.0, 4.0), (10.0, 4.0), (10.0, 5.0), (9.0, 5.0)), ()),  # the @ against the right border
    ]
    assert (result.blocked_area_m2, result.filled_area_m2, result.filled_regions) == (24.0, 14.0, 1)
    assert result.obstacle_area_m2 == 24.0 + 14.0
    assert world.name == "tiny"
    assert world.description.startswith("MovingAI map tiny.map (10 x 8 cells of 1 m); 1 unreachable free region")
    assert "start and goal given" in world.description
    assert world.robot.radius_m == 0.25  # a quarter cell
    assert (world.sensor.rays, world.sensor.range_m) == (36, 3.0)


def test_start_in_the_room_keeps_it_as_a_hole_with_the_pillar_inside():
    result = import_map(TINY, start=(2.5, 3.5), goal=(6.5, 5.5))
    (world,) = result.worlds
    assert rings_of(world) == [
        (((0.0, 0.0), (10.0, 0.0), (10.0, 8.0), (0.0, 8.0)), (((2.0, 3.0), (2.0, 6.0), (7.0, 6.0), (7.0, 3.0)),)),
        (((4.0, 4.0), (5.0, 4.0), (5.0, 5.0), (4.0, 5.0)), ()),  # the pillar, an island in the hole
    ]
    assert (result.blocked_area_m2, result.filled_area_m2) == (24.0, 80.0 - 24.0 - 14.0)
    assert result.obstacle_area_m2 == 80.0 - 15.0 + 1.0
    assert world.clearance((3.0, 4.5)) == pytest.approx(1.0 - 0.25)  # 1 m from the hole's left wall and the pillar
    assert optimal_length(world) is not None


def test_cell_size_scales_the_frame():
    world = import_map(TINY, start=(1.25, 1.75), goal=(3.25, 2.75), cell_m=0.5).worlds[0]
    assert world.bounds == (0.0, 0.0, 5.0, 4.0)
    assert world.robot.radius_m == 0.125
    assert world.obstacles[0].vertices == ((0.0, 0.0), (5.0, 0.0), (5.0, 4.0), (0.0, 4.0))
    assert world.obstacles[0].holes == (((1.0, 1.5), (1.0, 3.0), (3.5, 3.0), (3.5, 1.5)),)


def _lattice_checks(result: MapImport, grid) -> None:
    """Blocked + filled cells == the obstacles, exactly; every vertex on the lattice; no collinear vertex."""
    world = result.worlds[0]
    s = grid.cell_m
    assert result.obstacle_area_m2 == pytest.approx(result.blocked_area_m2 + result.filled_area_m2, rel=1e-12)
    rows, cols = np.nonzero(grid.blocked)
    cells = shapely.union_all(shapely.box(grid.origin[0] + cols * s, grid.origin[1] + (grid.rows - 1 - rows) * s,
                                          grid.origin[0] + (cols + 1) * s, grid.origin[1] + (grid.rows - rows) * s))
    union = shapely.union_all(world.obstacle_polygons())
    assert cells.difference(union).area == pytest.approx(0.0, abs=1e-9)  # every blocked cell is obstacle
    assert union.difference(cells).area == pytest.approx(result.filled_area_m2, abs=1e-9)  # plus the pockets
    for obstacle in world.obstacles:
        for ring in obstacle.rings:
            v = np.asarray(ring)
            lattice = (v - grid.origin) / s
            np.testing.assert_allclose(lattice, np.rint(lattice), atol=1e-9)
            a, b = np.roll(v, 1, axis=0) - v, np.roll(v, -1, axis=0) - v
            assert np.all(np.abs(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]) > 1e-12)
            assert ring[0] == min(ring, key=lambda p: (p[1], p[0]))  # starts at its lowest, then leftmost vertex


def test_vendored_maze_imports_exactly():
    result = import_map(MAZE, pairs=1, seed=0)
    _lattice_checks(result, result.grid)
    assert result.grid.bounds == (0.0, 0.0, 32.0, 32.0)
    assert result.blocked_area_m2 == 234.0


def test_vendored_arena_imports_exactly():
    result = import_map(ARENA, pairs=1, seed=0)
    _lattice_checks(result, result.grid)
    world = result.worlds[0]
    assert world.bounds == (0.0, 0.0, 4.0, 3.0)
    assert result.blocked_area_m2 == pytest.approx(345 * 0.05**2)
    (wall,) = world.obstacles  # the arena's walls: one region, the arena its hole
    assert len(wall.holes) == 1
    assert world.robot.radius_m == 0.105


def test_imported_world_round_trips_through_toml(tmp_path):
    world = import_map(TINY, start=(2.5, 3.5), goal=(6.5, 5.5)).worlds[0]
    path = tmp_path / "tiny.toml"
    path.write_text(world.to_toml(), encoding="utf-8")
    assert dataclasses.replace(load_world(path), source=world.source) == world


# --- ROS map_server -------------------------------------------------------------------------------------


ROOM_ROS = (((-1.0, -2.0), (2.0, -2.0), (2.0, 0.5), (-1.0, 0.5)), (((-0.5, -1.5), (-0.5, 0.0), (1.5, 0.0),
                                                                     (1.5, -1.5)),))
PILLAR_ROS = (((0.0, -1.0), (0.5, -1.0), (0.5, -0.5), (0.0, -0.5)), ())


def test_ros_map_frame_thresholds_and_origin():
    grid = read_grid_map(TINY_ROS)
    assert (grid.rows, grid.cols, grid.cell_m, grid.origin) == (5, 6, 0.5, (-1.0, -2.0))
    assert grid.bounds == (-1.0, -2.0, 2.0, 0.5)
    assert not grid.blocked[1, 4]  # 206: occupancy 0.192 < free_thresh 0.196: free
    assert grid.blocked[0, 0]  # 205: occupancy 0.196078, unknown: blocked
    assert grid.blocked[2, 2]  # 0: occupied
    assert int(grid.blocked.sum()) == 30 - 11
    result = import_map(TINY_ROS, start=(-0.25, -1.25), goal=(1.25, -0.25))
    assert rings_of(result.worlds[0]) == [ROOM_ROS, PILLAR_ROS]
    assert result.obstacle_area_m2 == pytest.approx(19 * 0.25)
    assert result.worlds[0].robot.radius_m == 0.105


def test_ros_negate_flips_occupancy(tmp_path):
    shutil.copy(FIXTURES / "tiny.pgm", tmp_path)
    (tmp_path / "neg.yaml").write_text(TINY_ROS.read_text().replace("negate: 0", "negate: 1"))
    grid = read_grid_map(tmp_path / "neg.yaml")
    assert np.flatnonzero(~grid.blocked.ravel()).tolist() == [2 * 6 + 2]  # only the 0 pixel is free


@pytest.mark.parametrize("mode", ["L", "RGB", "RGBA", "P"])
def test_ros_png_gives_the_same_map(tmp_path, mode):
    from PIL import Image

    values = np.asarray(Image.open(FIXTURES / "tiny.pgm"))
    image = Image.fromarray(values, mode="L")
    image = image.convert(mode) if mode != "L" else image
    image.save(tmp_path / "tiny.png")
    (tmp_path / "png.yaml").write_text(TINY_ROS.read_text().replace("tiny.pgm", "tiny.png"))
    np.testing.assert_array_equal(read_grid_map(tmp_path / "png.yaml").blocked, read_grid_map(TINY_ROS).blocked)


def test_ros_yaml_comments_quotes_and_mode(tmp_path):
    shutil.copy(FIXTURES / "tiny.pgm", tmp_path)
    text = ("image: 'tiny.pgm'   # the image\nresolution: 0.5\norigin: [ -1.0 , -2.0, 0 ]\nnegate: 0\n"
            "occupied_thresh: 0.65\nfree_thresh: 0.196\nmode: trinary\n")
    (tmp_path / "m.yaml").write_text(text)
    np.testing.assert_array_equal(read_grid_map(tmp_path / "m.yaml").blocked, read_grid_map(TINY_ROS).blocked)


# --- placements: scen, pairs ----------------------------------------------------------------------------


def test_scen_gives_cell_centres_counted_from_the_top_left():
    grid = read_grid_map(TINY)
    assert read_scen(FIXTURES / "tiny.scen", 0, grid) == ((0.5, 0.5), (9.5, 7.5), 2)
    assert read_scen(FIXTURES / "tiny.scen", 1, grid) == ((3.5, 4.5), (5.5, 5.5), 3)
    world = import_map(TINY, scen=FIXTURES / "tiny.scen", index=1).worlds[0]
    assert (world.robot.start, world.goal.position) == ((3.5, 4.5), (5.5, 5.5))
    assert world.name == "tiny_scen1"
    assert "start and goal of tiny.scen line 3 (index 1)" in world.description
    assert len(world.obstacles[0].holes) == 1  # the room, kept


def test_pairs_are_seeded_roomy_far_apart_and_solvable():
    result = import_map(MAZE, pairs=3, seed=7)
    assert [w.name for w in result.worlds] == ["maze-32-32-4_pair0", "maze-32-32-4_pair1", "maze-32-32-4_pair2"]
    again = import_map(MAZE, pairs=2, seed=7)
    assert again.worlds == result.worlds[:2]  # pair k does not depend on how many pairs are drawn
    other = import_map(MAZE, pairs=3, seed=8)
    assert [w.robot.start for w in other.worlds] != [w.robot.start for w in result.worlds]
    for world in result.worlds:
        start, goal = np.asarray(world.robot.start), np.asarray(world.goal.position)
        assert np.all(np.mod(np.concatenate([start, goal]), 1.0) == 0.5)  # cell centres
        assert world.clearance(start) >= world.robot.radius_m - 1e-9
        assert world.clearance(goal) >= world.robot.radius_m - 1e-9
        # far apart: half the diagonal of the bounding box of the free cells' centres (the maze's top row
        # and left column are walls: centres 1.5 .. 31.5)
        assert np.hypot(*(goal - start)) >= PAIR_SEPARATION * math.hypot(30.0, 30.0)
        assert optimal_length(world) is not None
        assert "seeded pair" in world.description and "of seed 7" in world.description


def test_open_world_loads_maps_and_world_files(tmp_path):
    world = open_world(TINY, start=(0.5, 0.5), goal=(9.5, 7.5))
    assert world == import_map(TINY, start=(0.5, 0.5), goal=(9.5, 7.5)).worlds[0]
    assert open_world(MAZE) == import_map(MAZE, pairs=1, seed=0).worlds[0]
    assert open_world(MAZE, seed=3) == import_map(MAZE, pairs=1, seed=3).worlds[0]
    path = tmp_path / "w.toml"
    path.write_text(world.to_toml())
    assert open_world(path) == dataclasses.replace(world, source=str(path))
    err = error(open_world, path, start=(1.0, 1.0))
    assert str(err) == f"{path}: start: only for grid maps (.map, .yaml, .yml), not a world file"


def test_robot_and_sensor_options():
    world = import_map(TINY, start=(0.5, 0.5), goal=(9.5, 7.5), radius_m=0.4, rays=72, range_m=5.0).worlds[0]
    assert (world.robot.radius_m, world.sensor.rays, world.sensor.range_m) == (0.4, 72, 5.0)


def test_goal_beyond_a_passage_narrower_than_the_robot(tmp_path):
    path = tmp_path / "gap.map"
    path.write_text("type octile\nheight 3\nwidth 7\nmap\n...@...\n.......\n...@...\n")
    assert import_map(path, start=(1.5, 1.5), goal=(5.5, 1.5), radius_m=0.45).worlds  # 0.9 m fits the 1 m gap
    err = error(import_map, path, start=(1.5, 1.5), goal=(5.5, 1.5), radius_m=0.6)
    assert (err.key, err.source) == ("goal", str(path))
    assert "not reachable from the start (1.5, 1.5) by the robot (radius 0.6 m)" in err.message


# --- bad input: one line naming the file and the key ------------------------------------------------------


MAP_HEAD = "type octile\nheight 2\nwidth 3\nmap\n"


@pytest.mark.parametrize(("text", "key", "fragment"), [
    ("", "file", "empty file"),
    ("type tile\nheight 2\nwidth 3\nmap\n...\n...\n", "line 1", "expected 'type octile', got 'type tile'"),
    ("type octile\nheight 2\nmap\n...\n...\n", "width", "missing from the header"),
    ("type octile\nheight two\nwidth 3\nmap\n", "height", "expected a positive integer, got 'two'"),
    ("type octile\nheight 0\nwidth 3\nmap\n", "height", "expected a positive integer, got '0'"),
    ("type octile\nheight 2\nheight 2\nwidth 3\nmap\n", "line 3", "'height' given twice"),
    ("type octile\nheight 2\nwidth 3\nsize 6\nmap\n", "line 4", "expected 'height H', 'width W' or 'map'"),
    ("type octile\nheight 2\nwidth 3\n", "map", "truncated: no 'map' line"),
    (MAP_HEAD + "...\n", "map", "truncated: height is 2 but the file has 1 rows"),
    (MAP_HEAD + "...\n..\n", "line 6", "row 1 has 2 characters, width is 3"),
    (MAP_HEAD + "...\n....\n", "line 6", "row 1 has 4 characters, width is 3"),
    (MAP_HEAD + "...\n...\n...\n", "line 7", "more rows than the height 2"),
    (MAP_HEAD + "...\n.x.\n", "line 6", "unknown character 'x' in column 1"),
])
def test_bad_movingai_file(tmp_path, text, key, fragment):
    path = tmp_path / "bad.map"
    path.write_text(text)
    err = error(read_grid_map, path)
    assert (err.source, err.key) == (str(path), key), str(err)
    assert fragment in err.message, str(err)


def test_map_file_problems(tmp_path):
    assert str(error(read_grid_map, tmp_path / "none.map")) == f"{tmp_path / 'none.map'}: file: no such file"
    binary = tmp_path / "bin.map"
    binary.write_bytes(b"type octile\n\xff\xfe")
    assert error(read_grid_map, binary).message.startswith("not valid UTF-8")
    assert error(read_grid_map, tmp_path / "w.png").message.startswith("not a map file")
    assert error(read_grid_map, TINY, cell_m=0.0).key == "cell_m"
    assert error(read_grid_map, TINY_ROS, cell_m=1.0).message.startswith("a ROS map has its own resolution")
    crlf = tmp_path / "crlf.map"
    crlf.write_bytes(TINY.read_bytes().replace(b"\n", b"\r\n"))
    np.testing.assert_array_equal(read_grid_map(crlf).blocked, read_grid_map(TINY).blocked)


YAML = TINY_ROS.read_text()


@pytest.mark.parametrize(("change", "key", "fragment"), [
    (("image: tiny.pgm\n", ""), "image", "missing required key"),
    (("negate: 0\n", ""), "negate", "missing required key"),
    (("free_thresh: 0.196\n", ""), "free_thresh", "missing required key"),
    (("resolution:", "resolutoin:"), "line 3", "unknown key 'resolutoin' (did you mean 'resolution'?)"),
    (("negate: 0\n", "negate: 0\nnegate: 1\n"), "line 6", "'negate' repeats line 5"),
    (("negate: 0\n", "  - negate\n"), "line 5", "expected 'key: value'"),
    (("resolution: 0.5", "resolution: fine"), "resolution", "expected a number, got 'fine'"),
    (("resolution: 0.5", "resolution: 0"), "resolution", "must be > 0"),
    (("resolution: 0.5", "resolution: nan"), "resolution", "expected a number"),
    (("[-1.0, -2.0, 0.0]", "[-1.0, -2.0]"), "origin", "expected [x, y, yaw] (3 numbers)"),
    (("[-1.0, -2.0, 0.0]", "[-1.0, -2.0, 0.5]"), "origin", "yaw must be 0"),
    (("[-1.0, -2.0, 0.0]", "[1e300, -2.0, 0.0]"), "origin", "x must be in [-1,000,000, 1,000,000] m (got 1e+300)"),
    (("negate: 0", "negate: 2"), "negate", "expected 0 or 1, got '2'"),
    (("free_thresh: 0.196", "free_thresh: 1.5"), "free_thresh", "must be in [0, 1]"),
    (("free_thresh: 0.196", "free_thresh: 0.7"), "free_thresh", "must be <= occupied_thresh (0.65)"),
    (("negate: 0\n", "negate: 0\nmode: raw\n"), "mode", "expected 'trinary' or 'scale', got 'raw'"),
    (("image: tiny.pgm", "image: nothere.pgm"), "image", "nothere.pgm: no such file"),
    (("image: tiny.pgm", "image: ''"), "image", "empty file name"),
    (("image: tiny.pgm", "image: ."), "image", "is a directory, not an image"),
])
def test_bad_ros_yaml(tmp_path, change, key, fragment):
    shutil.copy(FIXTURES / "tiny.pgm", tmp_path)
    assert change[0] in YAML
    path = tmp_path / "bad.yaml"
    path.write_text(YAML.replace(*change))
    err = error(read_grid_map, path)
    assert (err.source, err.key) == (str(path), key), str(err)
    assert fragment in err.message, str(err)


@pytest.mark.parametrize(("content", "fragment"), [
    (b"GIF89a\x01\x00\x01\x00", "not a PGM or PNG image"),
    (b"P6\n1 1\n255\n\x00\x00\x00", "not a PGM or PNG image"),  # a colour PPM
    (b"P5\n6 5\n255\n" + bytes(10), "cannot read the image (image file is truncated"),
    (b"\x89PNG\r\n\x1a\n" + bytes(20), "cannot read the image"),
])
def test_bad_ros_image(tmp_path, content, fragment):
    (tmp_path / "tiny.pgm").write_bytes(content)
    path = tmp_path / "m.yaml"
    path.write_text(YAML)
    err = error(read_grid_map, path)
    assert (err.source, err.key) == (str(path), "image"), str(err)
    assert fragment in err.message, str(err)


@pytest.mark.parametrize(("kwargs", "source", "key", "fragment"), [
    ({"start": (4.5, 4.5), "goal": (0.5, 0.5)}, TINY, "start",
     "(4.5, 4.5) is in a wall (blocked cell: column 4, row 3"),
    ({"start": (0.5, 0.5), "goal": (10.5, 1.0)}, TINY, "goal", "(10.5, 1) is outside the map (0, 0, 10, 8)"),
    ({"start": (0.5, 0.5), "goal": (3.5, 4.5)}, TINY, "goal", "is not connected to the start (0.5, 0.5)"),
    ({"start": (0.5, 0.5)}, TINY, "goal", "missing (start and goal go together)"),
    ({"start": (0.5, 0.5), "goal": (9.5, 7.5), "pairs": 2}, TINY, "pairs", "give one of start/goal, scen or pairs"),
    ({}, TINY, "start", "give start and goal, a scen file and index, or a number of pairs"),
    ({"pairs": 0}, TINY, "pairs", "expected an integer >= 1, got 0"),
    ({"pairs": 1, "seed": -1}, TINY, "seed", "expected an integer >= 0, got -1"),
    ({"pairs": 1, "index": 0}, TINY, "index", "only with a scen file"),
    ({"start": (0.5, 0.5), "goal": (9.5, 7.5), "radius_m": -1.0}, TINY, "radius_m", "must be a finite number > 0"),
    ({"start": (0.5, 0.5), "goal": (9.5, 7.5), "rays": 0}, TINY, "rays", "expected an integer >= 1"),
    ({"start": (0.8, 4.0), "goal": (9.5, 7.5)}, TINY, "robot.start",
     "too close to obstacles[1] (clearance -0.05 m < 0)"),
    ({"pairs": 1, "radius_m": 3.0}, TINY, "radius_m", "the robot (radius 3 m) fits nowhere in the free space"),
    ({"scen": FIXTURES / "tiny.scen", "index": 2}, FIXTURES / "tiny.scen", "line 4",
     "start (4.5, 4.5) is in a wall"),
    ({"scen": FIXTURES / "tiny.scen", "index": 3}, FIXTURES / "tiny.scen", "index",
     "3 is out of range: the file has 3 scenarios"),
    ({"scen": FIXTURES / "tiny.scen"}, TINY, "index", "missing"),
])
def test_bad_placement(kwargs, source, key, fragment):
    err = error(import_map, TINY, **kwargs)
    assert (err.source, err.key) == (str(source), key), str(err)
    assert fragment in err.message, str(err)


@pytest.mark.parametrize(("text", "key", "fragment"), [
    ("0\ttiny.map\t10\t8\t0\t7\t9\t0\t1.0\n", "line 1", "expected 'version 1'"),
    ("version 1\n0\ttiny.map\t10\t8\t0\t7\t9\n", "line 2", "expected 9 fields"),
    ("version 1\n0\ttiny.map\t12\t8\t0\t7\t9\t0\t1.0\n", "line 2", "map size 12 x 8 does not match tiny.map (10 x 8)"),
    ("version 1\n0\ttiny.map\t10\t8\t0\t8\t9\t0\t1.0\n", "line 2", "start cell (0, 8) is outside the 10 x 8 map"),
    ("version 1\n0\ttiny.map\t10\t8\t0\t-7\t9\t0\t1.0\n", "line 2", "sy: expected a non-negative integer"),
    ("version 1\n0\tother-10-8.map\t10\t8\t0\t7\t9\t0\t1.0\n", "line 2",
     "the scenario is for map 'other-10-8.map', not tiny.map"),  # the same size: only the name tells
])
def test_bad_scen(tmp_path, text, key, fragment):
    path = tmp_path / "bad.scen"
    path.write_text(text)
    err = error(import_map, TINY, scen=path, index=0)
    assert (err.source, err.key) == (str(path), key), str(err)
    assert fragment in err.message, str(err)


def test_a_scen_may_name_its_map_with_directories_and_in_another_case(tmp_path):
    path = tmp_path / "dir.scen"
    path.write_text("version 1\n0\tmaps/small/TINY.map\t10\t8\t0\t7\t9\t0\t1.0\n")
    assert import_map(TINY, scen=path, index=0).worlds[0].robot.start == import_map(
        TINY, scen=FIXTURES / "tiny.scen", index=0).worlds[0].robot.start


def test_pairs_need_a_radius_of_clearance(tmp_path):
    path = tmp_path / "corridor.map"
    path.write_text("type octile\nheight 3\nwidth 9\nmap\n@@@@@@@@@\n.........\n@@@@@@@@@\n")
    world = import_map(path, pairs=1).worlds[0]  # every centre is 0.5 m from a wall: clearance 0.25 m = r
    assert world.clearance(world.robot.start) == pytest.approx(0.25)
    assert abs(world.goal.position[0] - world.robot.start[0]) >= PAIR_SEPARATION * 8.0  # centres 0.5 .. 8.5
    err = error(import_map, path, pairs=1, radius_m=0.3)  # fits (0.3 < 0.5 m) but has no 0.3 m to spare
    assert (err.key, err.message) == ("pairs", "no room for pairs: fewer than 2 cell centres with 0.3 m of "
                                               "clearance for the robot in the largest free region")
    assert optimal_length(world) is not None


def test_pairs_cross_a_door_only_when_the_robot_passes_it(tmp_path):
    # two rooms (6 x 5 and 4 x 5 cells) joined by a one-cell door in column 6: a 0.45 m robot (0.9 m wide)
    # passes it and every pair, far apart, lies on both sides; a 0.55 m one does not, and the pairs stay
    # in the larger room
    path = tmp_path / "rooms.map"
    path.write_text("type octile\nheight 5\nwidth 11\nmap\n" + "......@....\n" * 2 + "...........\n"
                    + "......@....\n" * 2)
    for world in import_map(path, pairs=4, seed=1, radius_m=0.45).worlds:
        assert sorted([world.robot.start[0] < 6.0, world.goal.position[0] < 6.0]) == [False, True]
        assert optimal_length(world) is not None
    for world in import_map(path, pairs=4, seed=1, radius_m=0.55).worlds:
        assert world.robot.start[0] < 6.0 and world.goal.position[0] < 6.0
        assert optimal_length(world) is not None
