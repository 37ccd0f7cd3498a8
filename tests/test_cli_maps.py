"""`ebapf worlds import` and grid maps given to `run`, `compare` and `bench`, through typer's CliRunner."""

from __future__ import annotations

import csv
import dataclasses
import json

import pytest
from typer.testing import CliRunner

from ebapf_sim.cli import app
from ebapf_sim.world import import_map, load_world
from tests.conftest import WORLDS
from tests.test_maps import FIXTURES, MAZE, TINY, TINY_ROS

runner = CliRunner()


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args])


def assert_bad(result, fragment: str) -> None:
    assert result.exit_code == 2, result.output
    assert fragment in result.stderr, result.stderr
    assert len(result.stderr.strip().splitlines()) == 1, result.stderr
    assert "Traceback" not in result.output


def test_import_with_start_and_goal_writes_the_world(tmp_path):
    out = tmp_path / "room.toml"
    r = invoke("worlds", "import", TINY, "--out", out, "--start", "2.5,3.5", "--goal", "6.5,5.5")
    assert r.exit_code == 0, r.output
    assert f"wrote {out} (tiny, 2 obstacles" in r.stdout
    expected = import_map(TINY, start=(2.5, 3.5), goal=(6.5, 5.5)).worlds[0]
    assert dataclasses.replace(load_world(out), source=expected.source) == expected
    assert [p.name for p in tmp_path.iterdir()] == ["room.toml"]  # no temporary file left


def test_import_pairs_into_a_new_directory(tmp_path):
    out = tmp_path / "maze"
    r = invoke("worlds", "import", MAZE, "--out", out, "--pairs", "3", "--seed", "2", "--radius-m", "0.3",
               "--rays", "72", "--range-m", "4")
    assert r.exit_code == 0, r.output
    names = sorted(p.name for p in out.iterdir())
    assert names == ["maze-32-32-4_pair0.toml", "maze-32-32-4_pair1.toml", "maze-32-32-4_pair2.toml"]
    expected = import_map(MAZE, pairs=3, seed=2, radius_m=0.3, rays=72, range_m=4.0).worlds
    for world in expected:
        assert dataclasses.replace(load_world(out / f"{world.name}.toml"), source=world.source) == world


def test_import_scen_line_and_cell_size(tmp_path):
    r = invoke("worlds", "import", TINY, "--out", tmp_path, "--scen", FIXTURES / "tiny.scen", "--index", "1",
               "--cell-m", "0.5")
    assert r.exit_code == 0, r.output
    world = load_world(tmp_path / "tiny_scen1.toml")
    assert (world.robot.start, world.goal.position, world.bounds) == ((1.75, 2.25), (2.75, 2.75), (0, 0, 5, 4))


def test_import_without_placement_draws_one_pair(tmp_path):
    r = invoke("worlds", "import", MAZE, "--out", tmp_path / "m.toml")
    assert r.exit_code == 0, r.output
    assert load_world(tmp_path / "m.toml").name == "maze-32-32-4_pair0"


@pytest.mark.parametrize(("args", "fragment"), [
    (["--pairs", "2", "--out", "{tmp}/two.toml"], "--out: --pairs 2 writes 2 files: give a directory"),
    (["--out", "{tmp}/nodir/sub/w.toml", "--pairs", "1"], "directory {tmp}/nodir/sub does not exist"),
    (["--out", "{tmp}/nodir/sub", "--pairs", "1"], "--out: directory {tmp}/nodir does not exist"),
    (["--out", "{tmp}/w.toml", "--start", "0.5"], "--start: expected X,Y in metres, got '0.5'"),
    (["--out", "{tmp}/w.toml", "--start", "0.5,0.5", "--goal", "4.5,4.5"], "goal (4.5, 4.5) is in a wall"),
    (["--out", "{tmp}/w.toml", "--start", "0.5,0.5", "--goal", "3.5,4.5"], "is not connected to the start"),
    (["--out", "{tmp}/w.toml", "--start", "0.5,0.5", "--pairs", "1"], "give one of start/goal, scen or pairs"),
    (["--out", "{tmp}/w.toml", "--scen", "{tmp}/none.scen", "--index", "0"], "none.scen: file: no such file"),
])
def test_import_bad_input_writes_nothing(tmp_path, args, fragment):
    r = invoke("worlds", "import", TINY, *[a.format(tmp=tmp_path) for a in args])
    assert_bad(r, fragment.format(tmp=tmp_path))
    assert list(tmp_path.iterdir()) == []


def test_import_bad_map_file_writes_nothing(tmp_path):
    bad = tmp_path / "bad.map"
    bad.write_text("type octile\nheight 4\nwidth 3\nmap\n...\n...\n")
    r = invoke("worlds", "import", bad, "--out", tmp_path / "out", "--pairs", "1")
    assert_bad(r, f"{bad}: map: truncated: height is 4 but the file has 2 rows")
    assert [p.name for p in tmp_path.iterdir()] == ["bad.map"]
    r = invoke("worlds", "import", WORLDS / "paper_collinear.toml", "--out", tmp_path / "w.toml")
    assert_bad(r, "file: not a map file (expected one of .map, .yaml, .yml)")


def test_import_into_a_new_directory_its_parent_cannot_take_is_bad_input(tmp_path, monkeypatch):
    from tests.test_fileio import refuse_writes_to

    (tmp_path / "ro").mkdir()
    refuse_writes_to(monkeypatch, tmp_path / "ro")
    r = invoke("worlds", "import", MAZE, "--out", tmp_path / "ro" / "sub", "--pairs", "2")
    assert_bad(r, f"--out: {tmp_path / 'ro' / 'sub'}: directory {tmp_path / 'ro'} is not writable")
    assert not (tmp_path / "ro" / "sub").exists()


def test_import_does_not_overwrite_without_force(tmp_path):
    out = tmp_path / "w.toml"
    out.write_text("keep")
    r = invoke("worlds", "import", TINY, "--out", out, "--start", "0.5,0.5", "--goal", "9.5,7.5")
    assert_bad(r, f"--out: {out} exists (overwrite it with --force)")
    assert out.read_text() == "keep"
    r = invoke("worlds", "import", TINY, "--out", out, "--start", "0.5,0.5", "--goal", "9.5,7.5", "--force")
    assert r.exit_code == 0, r.output
    assert load_world(out).name == "tiny"


def test_run_loads_a_map_directly():
    r = invoke("run", TINY_ROS, "--start", "-0.25,-1.25", "--goal", "1.25,-0.25", "-c", "ebapf_plus",
               "--max-steps", "200", "--json")
    assert r.exit_code == 0, r.output
    row = json.loads(r.stdout)
    assert row["world"] == "tiny"
    assert row["steps"] <= 200
    shown = invoke("worlds", "show", MAZE)  # a map without placement: its seeded pair 0
    assert shown.exit_code == 0, shown.output
    assert shown.stdout == import_map(MAZE, pairs=1, seed=0).worlds[0].to_toml()


@pytest.mark.parametrize(("args", "fragment"), [
    ([TINY, "--start", "0.5,0.5", "--goal", "99,1"], "goal: goal (99, 1) is outside the map (0, 0, 10, 8)"),
    ([WORLDS / "paper_collinear.toml", "--radius-m", "0.3"],
     f"--radius-m: only for grid maps (.map, .yaml, .yml); {WORLDS / 'paper_collinear.toml'} is a world file"),
    (["paper_collinear", "--scen", "x.scen", "--index", "0"], "--scen: only for grid maps"),
    ([TINY, "--start", "a,b", "--goal", "1,1"], "--start: expected X,Y in metres, got 'a,b'"),
])
def test_run_bad_map_input(args, fragment):
    assert_bad(invoke("run", *args), fragment)


def test_compare_and_bench_take_maps(tmp_path):
    r = invoke("compare", TINY_ROS, "--start", "-0.25,-1.25", "--goal", "1.25,-0.25", "-c", "apf", "--seeds", "1",
               "--json")
    assert r.exit_code == 0, r.output
    assert json.loads(r.stdout)["world"] == "tiny"
    out = tmp_path / "r.csv"
    r = invoke("bench", MAZE, "-c", "apf", "--seeds", "1", "--workers", "1", "--out", out)
    assert r.exit_code == 0, r.output
    with out.open() as f:
        assert [row["world"] for row in csv.DictReader(f)] == ["maze-32-32-4_pair0"]
