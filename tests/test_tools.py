"""The developer scripts in tools/: a bad argument is one line on stderr, exit 2, nothing written; and the sweep
timer's JSON. Each case runs the script in a fresh interpreter (about a second of imports), in a scratch directory,
and fails before any work; timings themselves are never tested."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys

import pytest

from tests.conftest import ROOT

TOOLS = ROOT / "tools"
MAP = ROOT / "tests" / "fixtures" / "tiny.map"


def run_tool(name: str, *args: str, cwd) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(TOOLS / name), *args], cwd=cwd, capture_output=True, text=True,
                          timeout=120)


def _results(tmp):  # a finished sweep's file, as results/ holds them
    return shutil.copy(ROOT / "results" / "realmaps_dev.csv", tmp / "done.csv")


BAD = [  # (tool, arguments ({tmp}: the scratch directory), what the line says)
    ("bench_sweep.py", ["--controllers", "apf,bogus"], "argument --controllers: unknown controller 'bogus'"),
    ("bench_sweep.py", ["--workers", "0"], "argument --workers: must be >= 1"),
    ("realmaps.py", [str(MAP), "--pairs", "1", "--out", "{tmp}/done.csv"], "already holds results"),
    ("realmaps.py", ["--table", "{tmp}/missing.csv"], "argument --table: {tmp}/missing.csv: no such file"),
    ("readme_table.py", [str(ROOT / "pyproject.toml")], "not the result file of a sweep"),
    ("param_table.py", ["--limits", "extra"], "unrecognized arguments: extra"),
    ("gen_maps.py", ["--out", "{tmp}/maps", "--seeds", "5-2"], "argument --seeds: 5-2: an empty range"),
    ("generate_suite.py", ["{tmp}/done.csv", "--per-kind", "1"], "exists and is not a directory"),
    ("bench_scenes.py", ["--movers", "a,b"], "argument --movers: expected an integer"),
    ("bench_step.py", ["--record-parts"], "--record-parts: only with --record or --record-only"),
    ("bench_step.py", ["--world", str(MAP)], "a grid map, not a world file"),
    ("bench_optimal.py", ["{tmp}/empty"], "{tmp}/empty: no world file or grid map in the directory"),
    ("import_maps.py", [str(MAP), "--repeat", "0"], "argument --repeat: must be >= 1"),
    ("eval_plus.py", ["--sets", "gen", "--json", "{tmp}/no/x.json"], "argument --json: {tmp}/no/x.json: directory"),
    ("bench_cli.py", ["--world", "{tmp}/missing.toml"], "--world {tmp}/missing.toml: no such world file"),
    ("bench_gym.py", ["--repeats", "0"], "argument --repeats: must be >= 1"),
    ("rrd_size.py", ["{tmp}/done.csv"], "argument rrd: {tmp}/done.csv: not a readable .rrd"),
]


@pytest.mark.parametrize(("tool", "args", "said"), BAD, ids=[f"{t}:{' '.join(a)[:30]}" for t, a, _ in BAD])
def test_a_bad_argument_is_one_line_exit_2_and_nothing_written(tmp_path, tool, args, said):
    _results(tmp_path)
    (tmp_path / "empty").mkdir()
    before = sorted(tmp_path.rglob("*"))
    res = run_tool(tool, *(a.replace("{tmp}", str(tmp_path)) for a in args), cwd=tmp_path)
    lines = res.stderr.splitlines()
    assert res.returncode == 2, res.stderr
    assert len(lines) == 1 and "Traceback" not in res.stderr, res.stderr
    assert lines[0].startswith(f"{tool}: error: ") and said.replace("{tmp}", str(tmp_path)) in lines[0], lines[0]
    assert res.stdout == ""
    assert sorted(tmp_path.rglob("*")) == before


def test_realmaps_without_arguments_prints_its_usage_and_writes_nothing(tmp_path):
    res = run_tool("realmaps.py", cwd=tmp_path)
    assert res.returncode == 2 and res.stdout == "" and "Traceback" not in res.stderr, res.stderr
    assert res.stderr.startswith("usage: realmaps.py") and res.stderr.splitlines()[-1].startswith("realmaps.py: error:")
    assert list(tmp_path.iterdir()) == []  # no results/realmaps.csv


def test_bench_sweep_prints_one_json_object(tmp_path):
    res = run_tool("bench_sweep.py", "--suite", "paper", "--controllers", "apf", "--seeds", "1", "--workers", "1",
                   "--repeats", "1", "--json", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert out["episodes"] == out["worlds"] == 3 and out["controllers"] == ["apf"]
    assert set(out["modes"]) == {"serial", "local x1"}
    assert all(m["rows_identical"] and len(m["wall_s"]) == 1 for m in out["modes"].values())
    assert list(tmp_path.iterdir()) == []
