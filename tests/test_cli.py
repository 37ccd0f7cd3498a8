"""The `ebapf` CLI through typer's CliRunner."""

import json

import pytest
from typer.testing import CliRunner

from ebapf_sim.cli import app
from tests.conftest import WORLDS

runner = CliRunner()


def invoke(*args):
    return runner.invoke(app, list(args), catch_exceptions=False)


def test_run_json_prints_exactly_one_object():
    r = invoke("run", str(WORLDS / "paper_collinear.toml"), "--controller", "apf", "--json")
    assert r.exit_code == 0
    obj = json.loads(r.stdout)  # the whole of stdout is one JSON object
    assert obj["controller"] == "apf"
    assert obj["outcome"] == "stalled"
    assert obj["equilibria"] >= 1


def test_run_by_name_with_overrides_and_summary():
    r = invoke("run", "paper_collinear", "--seed", "2", "--set", "sigma_deg=20", "--max-steps", "3000")
    assert r.exit_code == 0
    assert "reached the goal" in r.stdout
    assert "equilibria" in r.stdout


def test_the_summary_is_three_whole_lines_in_a_pipe(tmp_path):
    """Output that is not a terminal is not wrapped at 80 columns: each line of the summary is one line."""
    out = tmp_path / "r.rrd"
    r = invoke("run", "paper_collinear", "--seed", "2", "--max-steps", "3000", "--record", str(out))
    lines = r.stdout.splitlines()
    assert r.exit_code == 0 and len(lines) == 4, r.stdout
    assert lines[1].startswith("  steps ") and lines[1].endswith(" m)") and "× optimal" in lines[1]
    assert lines[2].startswith("  contacts ") and lines[2].endswith(" s") and " wall " in lines[2]
    assert lines[3] == f"  recording: {out}  (open it with: ebapf view {out})" and len(lines[3]) > 80


def test_run_exits_zero_on_timeout():
    r = invoke("run", "paper_collinear", "--max-steps", "20", "--json")
    assert r.exit_code == 0
    assert json.loads(r.stdout)["outcome"] == "timeout"


@pytest.mark.parametrize(("args", "fragment"), [
    (["--controller", "nope"], "unknown controller 'nope'"),
    (["--set", "kr"], "expected KEY=VALUE"),
    (["--set", "krr=2"], "krr: unknown parameter"),
    (["--set", "kr=abc"], "kr: expected float"),
    (["--set", "rho_min_m=5"], "rho_min_m"),
    (["--set", "vanish=later"], "vanish"),
])
def test_bad_flags_exit_2_with_one_line(args, fragment):
    r = runner.invoke(app, ["run", "paper_collinear", *args])
    assert r.exit_code == 2
    assert fragment in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert "Traceback" not in r.output


def test_bad_world_file_exit_2_and_nothing_written(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\nbounds = [0, 0, 10, 10]\n[robot]\nstart = [1, 1]\nradius = -1\n[goal]\n'
                   'position = [9, 9]\n')
    out = tmp_path / "out.rrd"
    r = runner.invoke(app, ["run", str(bad), "--record", str(out)])
    assert r.exit_code == 2
    assert r.stderr.strip() == f"error: {bad}: robot.radius: must be > 0, got -1"
    assert not out.exists()
    r = runner.invoke(app, ["run", str(tmp_path / "missing.toml")])
    assert r.exit_code == 2
    assert "no such file" in r.stderr


def test_worlds_list_show_validate(tmp_path):
    r = invoke("worlds", "list")
    assert r.exit_code == 0
    assert "paper-wall-gap" in r.stdout
    r = invoke("worlds", "show", "paper_wall_gap")
    assert r.exit_code == 0
    assert 'name = "paper-wall-gap"' in r.stdout
    bad = tmp_path / "bad.toml"
    bad.write_text("name = \n")
    r = runner.invoke(app, ["worlds", "validate", str(WORLDS / "u_trap.toml"), str(bad)])
    assert r.exit_code == 2
    assert "ok: " in r.stdout
    assert f"{bad}: toml:" in r.stderr


def test_controllers_lists_parameters():
    r = invoke("controllers")
    assert r.exit_code == 0
    for key in ("sigma_deg", "source_kr", "rho0_m", "max_steps"):
        assert key in r.stdout


def test_a_robot_dependent_bad_parameter_is_bad_input_and_writes_nothing(tmp_path):
    rrd = tmp_path / "x.rrd"
    r = runner.invoke(app, ["run", "paper_wall_gap", "--set", "source_rho0_m=0.5", "--record", str(rrd)])
    assert r.exit_code == 2
    assert r.stderr.startswith("error: source_rho0_m: must exceed source_offset_m + robot radius")
    assert len(r.stderr.strip().splitlines()) == 1
    assert not rrd.exists()


def test_a_bug_in_an_episode_is_not_reported_as_bad_input():
    from ebapf_sim.controllers import ApfController, register
    from ebapf_sim.controllers import registry as _registry

    class Buggy(ApfController):
        name = "test_buggy_value_error"

        def act(self, obs):
            raise ValueError("a bug, not a bad flag")

    register(Buggy.name, Buggy)
    try:
        r = runner.invoke(app, ["run", "paper_collinear", "-c", Buggy.name, "--json"])
    finally:
        _registry._REGISTRY.pop(Buggy.name, None)
    assert isinstance(r.exception, ValueError) and r.exit_code == 1


def test_the_command_skips_the_interpreter_teardown_but_keeps_its_status_output_and_exit_handlers(tmp_path):
    """``ebapf`` ends with ``os._exit`` after a command (see ``signals.cli_exit``): its exit status, every
    line it printed and what ``atexit`` handlers do (here: a file written by one) are as a normal exit's."""
    import os
    import subprocess
    import sys

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    marker = tmp_path / "atexit_ran"
    (tmp_path / "sitecustomize.py").write_text(
        "import atexit, pathlib\n"
        f"atexit.register(lambda: pathlib.Path({str(marker)!r}).write_text('yes'))\n")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), root])}

    def ebapf(*args: str) -> subprocess.CompletedProcess:
        marker.unlink(missing_ok=True)
        return subprocess.run([sys.executable, "-m", "ebapf_sim", *args], env=env, capture_output=True, text=True,
                              timeout=300, cwd=root)

    out = ebapf("controllers")
    assert out.returncode == 0, out.stderr
    assert "ebapf_plus" in out.stdout and out.stdout.endswith("\n")  # the whole table was flushed
    assert marker.read_text() == "yes"
    out = ebapf("run", str(tmp_path / "missing.toml"))
    assert out.returncode == 2 and out.stderr.count("\n") == 1 and "missing.toml" in out.stderr
    assert marker.read_text() == "yes"
    out = ebapf("run", "--no-such-flag")
    assert out.returncode == 2 and "--no-such-flag" in out.stderr
