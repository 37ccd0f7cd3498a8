"""Issue 9, class by class: bad input -> one line and the documented exit status; faults (a full disk, signals,
damaged result files, a killed parent) -> one line, a documented status, and no file that claims to be good.

Each class is a table of cases (input -> expected message fragment and exit status) where it can be one.
"""

from __future__ import annotations

import contextlib
import dataclasses
import errno
import json
import math
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from ebapf_sim import bench, run_episode
from ebapf_sim.cli import app
from ebapf_sim.controllers import ParamError, controller_class, controller_names
from ebapf_sim.limits import LIMITS, check, limits_markdown
from ebapf_sim.params import SimParams
from ebapf_sim.world import load_world, world_from_dict
from ebapf_sim.world.loader import FILE_KEYS
from tests.conftest import ROOT, WORLDS

runner = CliRunner()
FAST = {"max_steps": 300}


def cli(*args: str):
    return runner.invoke(app, list(args))


def one_line(r, status: int, fragment: str) -> None:
    """The result exited with ``status`` and one stderr line holding ``fragment``, and no traceback."""
    assert r.exit_code == status, (r.exit_code, r.output)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert fragment in lines[0], lines[0]
    assert "Traceback" not in r.output


def world_file(tmp_path: Path, *, bounds: str = "[0.0, 0.0, 10.0, 6.0]", robot: str = "", sensor: str = "",
               controller: str = "", obstacles: str = "", name: str = "w.toml") -> Path:
    text = (f'name = "t"\nbounds = {bounds}\n{obstacles}\n[robot]\nstart = [1.0, 3.0]\n{robot}\n'
            f'[goal]\nposition = [9.0, 3.0]\n')
    if sensor:
        text += f"[sensor]\n{sensor}\n"
    if controller:
        text += f"[controller]\n{controller}\n"
    path = tmp_path / name
    path.write_text(text)
    return path


def tiny_world():
    return world_from_dict({"name": "tiny", "bounds": [0.0, 0.0, 10.0, 6.0], "robot": {"start": [1.0, 3.0]},
                            "goal": {"position": [9.0, 3.0]},
                            "obstacles": [{"circle": {"center": [5.0, 3.0], "radius": 0.6}}]})


_MOVER = ("[[movers]]\ncircle = {{ center = [5.0, 5.0], radius = 0.3 }}\npath = [[5.0, 5.0], [8.0, 5.0]]\n"
          "speed = {speed}\nstart_offset_m = {offset}\n")


# -- 1. numbers the validator accepted but the simulator could not handle -------------------------------------

@pytest.mark.parametrize(("args", "fragment"), [
    (["--set", "kv=1e308"], "kv: must be in (0, 1,000,000] 1/s (got 1e+308)"),
    (["--set", "v=1e308"], "v_mps: must be in (0, 1,000] m/s"),
    (["--set", "q=1e308"], "q_n: must be in (0, 1,000,000] N"),
    (["--set", "dt=1e-300"], "dt_s: must be in [0.0001, 1] s"),
    (["--set", "dt=1e9"], "dt_s: must be in [0.0001, 1] s"),
    (["--set", "eq_window_s=1e308"], "eq_window_s: must be in (0, 3,600] s"),
    (["--set", "substeps=1000000000"], "substeps: must be an integer in [1, 1,000]"),
    (["--max-steps", str(10**12)], "max_steps: must be 0 or an integer in [1, 10,000,000]"),
    (["--set", "max_steps=1e12"], "max_steps: expected int"),
    (["--set", "cell=1e-6"], "cell_m: must be 0 or in [0.001, 100] m"),
    (["--set", "cell=0.001"], "grid cells over the bounds of"),
    (["--set", "sigma_deg=1e308"], "sigma_deg: must be in [0, 360] deg"),
    (["--set", "rho_min_m=1e-9"], "rho_min_m: must be in [0.0001, 1,000] m"),
    (["--set", "dt=0.5", "--set", "substeps=1"], "dt_s/substeps too large"),
    (["--record", "x.rrd", "--set", "max_steps=10000000"], "--record: 10,000,000 steps × 36 rays"),
])
def test_out_of_range_parameters_are_bad_input(args, fragment, tmp_path):
    args = [a if a != "x.rrd" else str(tmp_path / "x.rrd") for a in args]
    one_line(cli("run", str(WORLDS / "paper_collinear.toml"), *args), 2, fragment)
    assert not (tmp_path / "x.rrd").exists()


@pytest.mark.parametrize(("change", "key", "fragment"), [
    ({"robot": "mass = 1e308"}, "robot.mass", "must be in [0.001, 1,000,000] kg (got 1e+308)"),
    ({"robot": "max_force = 1e300"}, "robot.max_force", "must be in [0.001, 1,000,000,000] N"),
    ({"robot": "max_speed = 1e5"}, "robot.max_speed", "must be in [0.001, 1,000] m/s"),
    ({"robot": "radius = 1e-9"}, "robot.radius", "must be in [0.001, 100] m"),
    ({"robot": "heading_deg = 1e300"}, "robot.heading_deg", "must be in [-1,000,000, 1,000,000] deg"),
    ({"sensor": f"rays = {10**9}"}, "sensor.rays", "must be an integer in [1, 2,048]"),
    ({"sensor": "range = 1e308"}, "sensor.range", "must be in (0, 10,000] m"),
    ({"sensor": "noise_std = 1e9"}, "sensor.noise_std", "must be in [0, 1,000] m"),
    ({"bounds": "[0.0, 0.0, 1e5, 6.0]"}, "bounds", "the width must be in [0.01, 10,000] m"),
    ({"bounds": "[-1e308, 0.0, 10.0, 6.0]"}, "bounds", "item [0] must be in [-1,000,000, 1,000,000] m"),
    ({"controller": "max_steps = 1e12"}, "controller.max_steps", "must be 0 or an integer in [1, 10,000,000]"),
    ({"controller": "kv = 1e308"}, "controller.kv", "must be in (0, 1,000,000] 1/s"),
    ({"controller": "v = -1"}, "controller.v", "must be a finite number > 0"),
    ({"controller": "dt = 0.5\nsubsteps = 1"}, "dt_s/substeps too large", "robot.max_speed = 1 m/s"),
    ({"obstacles": _MOVER.format(speed="1e308", offset="0.0")}, "movers[0].speed", "must be in (0, 1,000] m/s"),
    ({"obstacles": _MOVER.format(speed="0.5", offset="1e300")}, "movers[0].start_offset_m",
     "must be in [0, 1,000,000] m"),
])
def test_out_of_range_world_values_are_bad_input_for_run_and_validate(tmp_path, change, key, fragment):
    path = world_file(tmp_path, **change)
    r = cli("run", str(path), "--controller", "apf")
    one_line(r, 2, fragment)
    assert str(path) in r.stderr and key in r.stderr
    if "controller" not in change:  # a [controller] value is judged against the controller that runs
        one_line(cli("worlds", "validate", str(path)), 2, fragment)


def test_robots_tables_have_the_robot_limits(tmp_path):
    path = tmp_path / "fleet.toml"
    path.write_text('name = "f"\nbounds = [0.0, 0.0, 10.0, 6.0]\n[[robots]]\nstart = [1.0, 3.0]\ngoal = [9.0, 3.0]\n'
                    'mass = 1e308\n[[robots]]\nstart = [1.0, 1.0]\ngoal = [9.0, 1.0]\n')
    one_line(cli("worlds", "validate", str(path)), 2, "robots[0].mass: must be in [0.001, 1,000,000] kg")


def test_every_number_a_user_gives_has_a_documented_limit():
    numeric = {"float", "int"}
    for cls in [SimParams] + [controller_class(n).Params for n in controller_names()]:
        for f in dataclasses.fields(cls):
            if f.type in numeric:
                assert f.name in LIMITS, f"{cls.__name__}.{f.name} has no entry in ebapf_sim.limits.LIMITS"
                check(f.name, getattr(cls(), f.name))  # the defaults are inside their ranges
    same = {"robots.goal_tolerance": "goal.tolerance"}  # a [[robots]] table has [robot]'s keys and a goal
    for table, keys in FILE_KEYS.items():
        for key, _ in keys:
            if key not in ("start", "position", "goal", "mode"):  # the numeric keys
                name = same.get(f"{table}.{key}", f"{'robot' if table == 'robots' else table}.{key}")
                assert name in LIMITS, f"world key {table}.{key} has no limit"
    assert "| `kv` | in (0, 1,000,000] |" in limits_markdown()


EXTREMES = [
    {"kv": 1e6, "v_mps": 1000.0, "ka": 1e6, "q_n": 1e6, "kr": 1e6, "rho_min_m": 1e-4, "f_sat_n": 1e-300},
    {"kv": 1e-300, "v_mps": 1e-300, "ka": 1e-300, "q_n": 1e-300, "kr": 1e-300, "d_max_m": 1e5, "rho0_m": 1e4},
    {"source_kr": 1e6, "source_fmax_n": 1e6, "source_offset_m": 1e-300, "sigma_deg": 360.0, "eq_window_s": 1e-300,
     "eq_progress_m": 1e4, "dt_s": 1e-4, "substeps": 1000, "max_steps": 30},
]


@pytest.mark.parametrize("robot", [{"mass": 1e6, "max_force": 1e9, "max_speed": 1000.0, "radius": 100.0},
                                   {"mass": 1e-3, "max_force": 1e-3, "max_speed": 1e-3, "radius": 1e-3}])
@pytest.mark.parametrize("params", EXTREMES)
def test_any_accepted_value_runs_without_nan(robot, params):
    size = 1000.0 if robot["radius"] > 1 else 10.0
    world = world_from_dict({"name": "x", "bounds": [0.0, 0.0, size, size], "robot": {"start": [size * 0.2] * 2,
                             **robot}, "goal": {"position": [size * 0.8] * 2}, "sensor": {"rays": 8}})
    params = {**params, "max_steps": params.get("max_steps", 60)}
    try:
        r = run_episode(world, "ebapf", seed=0, params=params)
    except ParamError as exc:  # a combination may be refused, always with one line naming what is wrong
        message = str(exc)
    else:
        message = ""
    if message:
        assert "\n" not in message and ":" in message
        return
    assert np.isfinite(r.trajectory).all() and math.isfinite(r.path_length_m) and r.steps >= 1


# -- 2. write failures -------------------------------------------------------------------------------------------

def _enospc(*_args, **_kwargs):
    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


def test_a_full_disk_during_a_recording_is_one_line_exit_1_and_no_file(tmp_path, monkeypatch):
    from ebapf_sim.recording import sink

    out = tmp_path / "r.rrd"
    monkeypatch.setenv("EBAPF_RECORD_WRITER", "inline")  # the failure is injected into this process's writer
    monkeypatch.setattr(sink, "_write", _enospc)
    r = cli("run", "paper_collinear", "--controller", "apf", "--record", str(out))
    one_line(r, 1, f"{out}: cannot write the recording (No space left on device); the incomplete recording "
                   "was removed")
    assert not out.exists() and r.stdout == ""


@pytest.fixture
def tiny_tmpfs(tmp_path):
    """A 200 KiB tmpfs (needs mount rights; skipped cleanly without them)."""
    where = tmp_path / "small"
    where.mkdir()
    try:
        done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=200k", "tmpfs", str(where)], capture_output=True,
                              timeout=20)
    except (OSError, subprocess.SubprocessError) as exc:
        pytest.skip(f"cannot mount a tmpfs here: {exc}")
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {done.stderr.decode().strip()}")
    try:
        yield where
    finally:
        subprocess.run(["umount", str(where)], capture_output=True, timeout=20)


def test_a_really_full_tmpfs(tiny_tmpfs):
    out = tiny_tmpfs / "r.rrd"
    r = cli("run", "paper_wall_gap", "--record", str(out))  # the recording is about 1 MB: the tmpfs fills
    one_line(r, 1, "cannot write the recording (No space left on device)")
    assert not out.exists()
    res = tiny_tmpfs / "res.csv"
    (tiny_tmpfs / "filler").write_bytes(b"\0" * (200 * 1024 - 4096 * 2))  # almost nothing left
    r = cli("bench", str(WORLDS / "paper_collinear.toml"), "-c", "apf", "--seeds", "40", "--workers", "1",
            "--set", "max_steps=30", "--out", str(res))
    assert r.exit_code == 1 and "Traceback" not in r.output, r.output
    assert "cannot write the results (No space left on device)" in r.stderr
    if res.exists():  # whatever is left holds whole rows only, readable by --resume
        assert bench.read_rows(res) == bench.read_rows(res) and res.read_text().endswith("\n")


def test_a_full_disk_while_generating_a_world_is_exit_1(tmp_path, monkeypatch):
    monkeypatch.setattr(bench, "write_atomic", _enospc)
    out = tmp_path / "g.toml"
    one_line(cli("worlds", "generate", "--kind", "maze", "--out", str(out)), 1,
             f"{out}: cannot write (No space left on device); nothing was written")
    assert not out.exists()


@pytest.mark.parametrize("path", ["/proc/x.rrd", "/sys/x.rrd"])
def test_an_output_that_cannot_be_opened_is_bad_input_before_anything_runs(path):
    if not Path(path).parent.is_dir():
        pytest.skip(f"no {Path(path).parent} here")
    one_line(cli("run", "paper_collinear", "--record", path), 2, f"--record: {path}: cannot be written")


@pytest.mark.parametrize("fail_at", [0, 1, 5])
def test_bench_out_on_a_full_disk_keeps_whole_rows_or_nothing(tmp_path, monkeypatch, fail_at):
    from ebapf_sim.bench import results

    calls = {"n": 0}
    real = results.write_all

    def flaky(fd, data):
        calls["n"] += 1
        if calls["n"] > fail_at:
            real(fd, data[: len(data) // 2])  # half a line reaches the disk, then it is full
            _enospc()
        real(fd, data)

    monkeypatch.setattr(results, "write_all", flaky)
    out = tmp_path / "res.csv"
    r = cli("bench", str(WORLDS / "paper_collinear.toml"), "-c", "apf", "--seeds", "4", "--workers", "1",
            "--set", "max_steps=30", "--out", str(out))
    assert r.exit_code == 1 and "Traceback" not in r.output
    assert r.stderr.strip().splitlines()[-1].startswith("error: ") and "No space left on device" in r.stderr
    if fail_at <= 1:  # the header, or the first row: no row was written
        assert not out.exists() and not bench.jsonl_path(out).exists()
        assert "nothing was written" in r.stderr
    else:
        lines = out.read_text().splitlines()
        assert out.read_text().endswith("\n") and lines[0] == ",".join(bench.ROW_FIELDS)
        assert len(bench.read_rows(out)) == len(bench.jsonl_path(out).read_text().splitlines())


# -- 3. interrupted recordings -----------------------------------------------------------------------------------

def test_a_batch_interrupted_while_handed_over_is_not_sent_again(tmp_path, world_of, monkeypatch):
    from ebapf_sim.recording import RerunRecorder, read_recording

    out = tmp_path / "i.rrd"
    rec = RerunRecorder(out, batch_steps=50)
    sent: list[str] = []
    real = rec._channel.send

    def send(method, *args):  # Ctrl-C in the middle of the second batch's hand-over
        if method == "batch" and args[2].steps is not None:
            rows = args[2].steps.rows
            sent.append(f"{int(rows[0, 0])}-{int(rows[-1, 0])}")
            if len(sent) == 2:
                raise KeyboardInterrupt
        return real(method, *args)

    monkeypatch.setattr(rec._channel, "send", send)
    with pytest.raises(KeyboardInterrupt):
        run_episode(world_of("paper_collinear"), "apf", params={"max_steps": 120}, recorder=rec)
    assert sent == ["0-49", "50-99"], sent  # the interrupted batch is lost, not sent again at close
    data = read_recording(out)  # a valid file with the steps handed over before the interrupt
    assert data.steps.tolist() == list(range(50))
    assert [e["kind"] for e in data.events][-1] == "interrupted"


def test_interrupt_before_the_recording_began_does_not_claim_a_file(tmp_path, monkeypatch):
    import ebapf_sim.episode

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(ebapf_sim.episode, "run_episode", interrupted)
    r = cli("run", "paper_collinear", "--record", str(tmp_path / "never.rrd"))
    assert r.exit_code == 130 and "keeps the steps" not in r.stderr and "interrupted: stopped" in r.stderr
    assert not (tmp_path / "never.rrd").exists()


def _ebapf(*args: str, **kw) -> subprocess.Popen:
    env = dict(os.environ, RERUN_ANALYTICS="0", PYTHONPATH=str(ROOT))
    return subprocess.Popen([sys.executable, "-m", "ebapf_sim", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            env=env, text=True, cwd=kw.get("cwd", ROOT))


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
@pytest.mark.parametrize("delay", [0.4, 0.9])  # during the imports, then (on this machine) around the episode start
def test_a_signal_at_start_up_is_one_line_and_130(sig, delay):
    p = _ebapf("run", "u_trap", "--max-steps", "100000")  # about 1 s to start, 4 more to escape the trap
    time.sleep(delay)
    p.send_signal(sig)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130, err
    assert len(err.strip().splitlines()) == 1 and err.startswith("interrupted"), err


@pytest.mark.slow
def test_usage_errors_are_one_line():
    p = _ebapf("run", "paper_collinear", "--seed", "-1")
    _, err = p.communicate(timeout=60)
    assert p.returncode == 2 and len(err.strip().splitlines()) == 1 and "'--seed'" in err, err


# -- 4. bench --resume on damaged result files -------------------------------------------------------------------

GOOD = None


def _good_row():
    global GOOD
    if GOOD is None:
        GOOD = bench.run_serial(bench.plan_tasks([tiny_world()], ["apf"], [0], [FAST], optimal=False))[0]
    return dict(GOOD)


@pytest.mark.parametrize(("line", "why"), [
    ("[1, 2, 3]", "not a row object (list)"),
    ("42", "not a row object (int)"),
    ('"text"', "not a row object (str)"),
    ("{not json", "not JSON"),
    ("\x00\xff\xfe binary", "not JSON"),
    ("ROW:seed=\"x\"", "seed 'x' is not a non-negative integer"),
    ("ROW:seed=1.5", "seed 1.5 is not a non-negative integer"),
    ("ROW:seed=null", "seed None is not a non-negative integer"),
    ("ROW:world=null", "no world"),
    ("ROW:controller=missing", "no controller"),
    ("ROW:params=\"{bad\"", "is not a JSON object"),
    ("ROW:params=\"[1]\"", "is not a JSON object"),
    ("ROW:steps=null", "steps None is not an integer"),
    ("ROW:reached_goal=\"yes\"", "reached_goal is not true or false"),
    ("ROW:outcome=3", "outcome 3 is not one of"),
    ("ROW:path_length_m=\"far\"", "path_length_m 'far' is not a number"),
])
def test_resume_skips_and_counts_what_it_cannot_use(tmp_path, line, why):
    good = _good_row()
    if line.startswith("ROW:"):
        key, _, value = line[4:].partition("=")
        bad = dict(good)
        if value == "missing":
            del bad[key]
        else:
            bad[key] = json.loads(value)
        line = json.dumps(bad)
    out = tmp_path / "r.csv"
    bench.rewrite_results(out, [good])
    with bench.jsonl_path(out).open("ab") as f:
        f.write(line.encode("utf-8", errors="surrogateescape") if "\x00" not in line else b"\x00\xff\xfe binary")
        f.write(b"\n")
    skipped = bench.Skipped()
    rows = bench.read_rows(out, skipped)
    assert rows == [{k: good[k] for k in bench.ROW_FIELDS}]
    assert skipped.count == 1 and why in str(skipped)
    tasks = bench.plan_tasks([tiny_world()], ["apf"], [0, 1], [FAST], optimal=False)
    seen = []
    rows = bench.run_sweep(tasks, out, resume=True, on_skipped=seen.append)
    assert [r["seed"] for r in rows] == [0, 1] and len(seen) == 1 and seen[0].count == 1
    assert len(bench.read_rows(out)) == 2  # the damaged line is gone from the rewritten files


def test_resume_from_the_command_line_says_what_it_skipped(tmp_path):
    out = tmp_path / "r.csv"
    args = ["bench", str(WORLDS / "paper_collinear.toml"), "-c", "apf", "--seeds", "2", "--workers", "1",
            "--set", "max_steps=30", "--out", str(out)]
    assert cli(*args).exit_code == 0
    with bench.jsonl_path(out).open("a") as f:
        f.write('{"world": "paper-collinear"}\n[]\n')
    r = cli(*args, "--resume")
    assert r.exit_code == 0, r.output
    said = [ln for ln in r.stderr.splitlines() if ln.startswith("resume: skipped")]
    assert len(said) == 1 and "2 unusable lines" in said[0]


@pytest.mark.parametrize(("content", "fragment"), [
    ("a,b,c\n1,2,3\n", "not the result file of a sweep"),
    (b"\x89PNG\r\n\x1a\n\x00\x00garbage", "not the result file of a sweep"),
])
def test_resume_refuses_a_csv_that_is_not_results(tmp_path, content, fragment):
    out = tmp_path / "r.csv"
    out.write_bytes(content if isinstance(content, bytes) else content.encode())
    r = cli("bench", str(WORLDS / "paper_collinear.toml"), "-c", "apf", "--seeds", "1", "--out", str(out), "--resume")
    one_line(r, 2, fragment)
    assert out.read_bytes() == (content if isinstance(content, bytes) else content.encode())


def test_resume_refuses_the_rows_of_another_sweep(tmp_path):
    out = tmp_path / "r.csv"
    bench.rewrite_results(out, [_good_row()])  # a row of world "tiny"
    before = out.read_bytes()
    r = cli("bench", str(WORLDS / "paper_collinear.toml"), "-c", "apf", "--seeds", "1", "--out", str(out), "--resume")
    one_line(r, 2, "1 of its rows belong to another sweep (e.g. tiny · apf · seed 0")
    assert out.read_bytes() == before


# -- 5. pathological files ---------------------------------------------------------------------------------------

def _deep(n: int) -> str:
    return 'name = "t"\nx = ' + "[" * n + "]" * n + "\n"


@pytest.mark.parametrize(("text", "fragment"), ids=["arrays-5000", "arrays-40", "tables-3000"], argvalues=[
    (_deep(5000), "toml: nested too deeply"),
    (_deep(40), "toml: nested more than 16 levels deep (must be an integer in [1, 16])"),
    ('name = "t"\na = ' + "{b = " * 3000 + "1" + "}" * 3000 + "\n", "toml: nested too deeply"),
])
def test_deep_nesting_is_one_line(tmp_path, text, fragment):
    path = tmp_path / "deep.toml"
    path.write_text(text)
    one_line(cli("worlds", "validate", str(path)), 2, fragment)


def test_a_huge_file_is_refused_before_it_is_read(tmp_path):
    path = tmp_path / "huge.toml"
    with path.open("wb") as f:
        f.truncate(LIMITS["file.bytes"].hi + 1)  # sparse: nothing is really written
    one_line(cli("worlds", "validate", str(path)), 2, "file: 33,554,433 bytes: too large")


@pytest.mark.parametrize(("obstacles", "fragment"), ids=["obstacles", "vertices"], argvalues=[
    ("obstacles = [" + ", ".join(["{circle = {center = [5.0, 5.0], radius = 0.1}}"] * 10_001) + "]",
     "obstacles: 10,001 obstacles: the count must be an integer in [0, 10,000]"),
    ("obstacles = [{polygon = [" + ", ".join(f"[{5 + math.cos(k / 1e4):.6f}, {3 + math.sin(k / 1e4):.6f}]"
                                               for k in range(200_001)) + "]}]",
     "obstacles: 200,001 vertices in all: the total must be an integer in [0, 200,000]"),
])
def test_too_many_obstacles_or_vertices_is_one_line(tmp_path, obstacles, fragment):
    path = world_file(tmp_path, obstacles=obstacles)
    one_line(cli("worlds", "validate", str(path)), 2, fragment)


def test_the_optimal_reference_of_a_big_world_is_announced(tmp_path, monkeypatch):
    import ebapf_sim.optimal

    obstacles = "obstacles = [" + ", ".join(
        f"{{polygon = [[{x}.2, {y}.2], [{x}.6, {y}.2], [{x}.6, {y}.6], [{x}.2, {y}.6]]}}"
        for x in range(2, 30) for y in range(2, 22)) + "]"  # 560 squares, 2,240 vertices
    path = world_file(tmp_path, bounds="[0.0, 0.0, 32.0, 24.0]", obstacles=obstacles)
    monkeypatch.setattr(ebapf_sim.optimal, "optimal_length", lambda world: None)  # what is tested is the note
    r = cli("run", str(path), "-c", "apf", "--max-steps", "5")
    assert r.exit_code == 0, r.output
    assert "note: t has 2,240 obstacle vertices: the optimal-path reference may take minutes" in r.stderr


# -- 6. sweeps and orphans ---------------------------------------------------------------------------------------

@pytest.mark.parametrize(("args", "fragment"), [
    (["--set", "dt=1e9"], "dt_s: must be in [0.0001, 1] s"),
    (["--set", "dt=0.5", "--set", "substeps=1"], "dt_s/substeps too large"),
    (["--grid", "kv=1,1e308"], "kv: must be in (0, 1,000,000] 1/s"),
])
def test_bench_validates_its_parameters_up_front(tmp_path, args, fragment):
    out = tmp_path / "r.csv"
    one_line(cli("bench", "paper_collinear", "-c", "apf", "--seeds", "1", "--out", str(out), *args), 2, fragment)
    assert not out.exists()


@pytest.mark.parametrize("size", ["inf", "1e308", "1e4", "7.9", "nan", "-3"])
def test_generate_size_is_bounded(tmp_path, size):
    out = tmp_path / "g.toml"
    one_line(cli("worlds", "generate", "--kind", "clutter", "--size", size, "--out", str(out)), 2,
             "--size: must be in [8, 100] m")
    assert not out.exists()


def _state(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return "gone"


@pytest.mark.slow
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_workers_die_when_the_bench_parent_is_killed(tmp_path):
    p = _ebapf("bench", "paper_complex", "-c", "ebapf", "--seeds", "8", "--workers", "2", "--out",
               str(tmp_path / "r.csv"))
    kids: list[int] = []
    deadline = time.monotonic() + 60
    while len(kids) < 2 and time.monotonic() < deadline:
        time.sleep(0.2)
        with contextlib.suppress(OSError, subprocess.SubprocessError):
            kids = [int(x) for x in subprocess.run(["pgrep", "-P", str(p.pid)], capture_output=True,
                                                    text=True).stdout.split()]
    assert len(kids) >= 2, "the workers did not start"
    p.kill()
    p.communicate(timeout=30)
    deadline = time.monotonic() + 10
    while any(_state(k) not in ("gone", "Z", "X") for k in kids) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert all(_state(k) in ("gone", "Z", "X") for k in kids), [(k, _state(k)) for k in kids]


# -- 7. the small ones -------------------------------------------------------------------------------------------

@pytest.mark.parametrize(("args", "fragment"), [
    (["--set", "max_steps=-5", "--max-steps", "10"], "--max-steps and --set max_steps: both set max_steps"),
    (["--set", "max_steps=5", "--max-steps", "10"], "--max-steps and --set max_steps: both set max_steps"),
])
def test_small_run_flags(args, fragment):
    one_line(cli("run", "paper_collinear", *args), 2, fragment)


def test_seed_names_its_flag():
    r = cli("run", "paper_collinear", "--seed", "-1")
    assert r.exit_code == 2 and "'--seed'" in r.output and "Traceback" not in r.output


@pytest.mark.parametrize(("line", "fragment"), [
    ("kv = -1", "controller.kv: must be a finite number > 0 (got -1.0)"),
    ("foo = 1", "controller.foo: unknown parameter"),
    ('vanish = "bogus"', "controller.vanish: must be one of spawn, influence, literal"),
    ("max_steps = 1e9", "controller.max_steps: must be 0 or an integer in [1, 10,000,000]"),
    ("dt_s = 1.0", "dt_s/substeps too large"),
])
def test_worlds_validate_and_list_judge_the_controller_table_as_run_does(tmp_path, line, fragment):
    f = tmp_path / "w.toml"
    f.write_text(f'name = "t"\nbounds = [0, 0, 10, 10]\n[robot]\nstart = [1, 1]\n[goal]\nposition = [9, 9]\n'
                 f'[controller]\n{line}\n')
    one_line(cli("worlds", "validate", str(f)), 2, f"{f}: {fragment}")
    one_line(cli("run", str(f)), 2, fragment)
    r = cli("worlds", "list", "--dir", str(tmp_path))
    assert r.exit_code == 1 and "invalid" in r.stdout


def test_worlds_list_exits_1_with_an_invalid_file(tmp_path):
    (tmp_path / "good.toml").write_text((WORLDS / "u_trap.toml").read_text())
    (tmp_path / "bad.toml").write_text('name = "x"\n')
    r = cli("worlds", "list", "--dir", str(tmp_path))
    assert r.exit_code == 1 and "invalid" in r.stdout and "u-trap" in r.stdout
    one_line(r, 1, f"{tmp_path / 'bad.toml'}: bounds: missing required key")


@pytest.mark.parametrize(("content", "fragment"), [
    (b"", "empty file, not a recording"),
    (b"hello, not a recording\n", "not a Rerun recording"),
])
def test_view_refuses_what_is_not_a_recording(tmp_path, content, fragment):
    path = tmp_path / "x.rrd"
    path.write_bytes(content)
    one_line(cli("view", str(path)), 2, fragment)


def test_view_refuses_a_directory_and_what_is_not_a_file(tmp_path):
    one_line(cli("view", str(tmp_path)), 2, f"{tmp_path}: is a directory, not a recording")
    one_line(cli("view", str(tmp_path / "none.rrd")), 2, "none.rrd: no such recording")


@pytest.mark.parametrize("command", [["run", "paper_collinear", "-c", "apf"],
                                     ["compare", "paper_collinear", "-c", "apf", "--seeds", "1"]])
def test_record_overwrites_a_recording_or_an_empty_file_and_nothing_else(tmp_path, command):
    mine = tmp_path / "mine.rrd"
    mine.write_text("my notes, not a recording\n")
    one_line(cli(*command, "--set", "max_steps=20", "--record", str(mine)), 2,
             f"--record: {mine}: exists and is not a Rerun recording; not overwritten")
    assert mine.read_text() == "my notes, not a recording\n"
    again = tmp_path / "again.rrd"
    again.touch()
    for _ in range(2):  # empty, then a recording: both overwritten
        assert cli(*command, "--set", "max_steps=20", "--record", str(again)).exit_code == 0
        assert again.read_bytes()[:4] == b"RRF2"


def test_a_real_recording_passes_the_view_check(tmp_path):
    from ebapf_sim.cli.view import RRD_MAGIC

    out = tmp_path / "ok.rrd"
    assert cli("run", "paper_collinear", "-c", "apf", "--max-steps", "20", "--record", str(out)).exit_code == 0
    assert out.read_bytes()[:4] == RRD_MAGIC
    assert load_world(WORLDS / "paper_collinear.toml").name == "paper-collinear"


def test_a_ctrl_c_that_typer_answers_itself_still_says_interrupted(monkeypatch, capsys):
    """A KeyboardInterrupt outside a command's own handler (here: while it opens the world) is turned into a
    silent exit 130 by typer; the command line still says ``interrupted``, once."""
    import ebapf_sim.cli.run

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(ebapf_sim.cli.run, "open_world", interrupted)
    with pytest.raises(SystemExit) as exc:
        app(args=["run", "paper_collinear"])
    assert exc.value.code == 130
    assert capsys.readouterr().err == "interrupted\n"


def test_a_ctrl_c_dropped_in_a_callback_from_c_is_raised_again():
    """Python prints and drops a KeyboardInterrupt raised inside a callback from C (numba loading its cache);
    the command line's start-up raises it again in the main thread."""
    code = textwrap.dedent("""
        import ctypes, sys, time
        from ebapf_sim import signals
        if sys.argv[1] == "cli":
            signals.cli_startup()
        def callback():
            raise KeyboardInterrupt
        ctypes.CFUNCTYPE(None)(callback)()
        try:
            for _ in range(500):
                time.sleep(0.001)
            print("went on")
        except KeyboardInterrupt:
            print("interrupted")
    """)
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    got = {mode: subprocess.run([sys.executable, "-c", code, mode], env=env, capture_output=True, text=True,
                                timeout=60).stdout.strip() for mode in ("plain", "cli")}
    assert got == {"plain": "went on", "cli": "interrupted"}
