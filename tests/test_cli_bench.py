"""`ebapf compare`, `ebapf bench` and `ebapf worlds generate` through typer's CliRunner."""

from __future__ import annotations

import csv
import json

import pytest
from typer.testing import CliRunner

from ebapf_sim import bench
from ebapf_sim.cli import app
from ebapf_sim.world import load_world
from tests.conftest import WORLDS
from tests.test_bench import CRASH, tiny_world
from tests.test_bench import test_controllers as test_controllers  # noqa: F401 (the autouse fixture)

runner = CliRunner()
FAST = ("--set", "max_steps=300")


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args], catch_exceptions=False)


@pytest.fixture
def world_file(tmp_path):
    path = tmp_path / "tiny.toml"
    path.write_text(tiny_world().to_toml())
    return path


def read_csv(path):
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


# --- bench ---------------------------------------------------------------------------------------------


def test_bench_writes_csv_and_jsonl_and_a_summary(tmp_path, world_file):
    out = tmp_path / "r.csv"
    r = invoke("bench", world_file, "-c", "apf,ebapf", "--seeds", 2, *FAST, "--workers", 2, "--out", out)
    assert r.exit_code == 0, r.output
    rows = read_csv(out)
    assert len(rows) == 4
    assert list(rows[0]) == list(bench.ROW_FIELDS)
    assert {(x["controller"], x["seed"]) for x in rows} == {("apf", "0"), ("apf", "1"), ("ebapf", "0"), ("ebapf", "1")}
    assert all(x["params"] == '{"max_steps":300}' and x["error"] == "" for x in rows)
    jl = [json.loads(line) for line in bench.jsonl_path(out).read_text().splitlines()]
    assert len(jl) == 4 and {j["world"] for j in jl} == {"tiny-trap"}
    assert "tiny-trap" in r.stdout and "success" in r.stdout and "sweep: 4 episodes in" in r.stdout


def test_bench_resume_runs_only_what_is_missing(tmp_path, world_file):
    out = tmp_path / "r.csv"
    assert invoke("bench", world_file, "-c", "apf", "--seeds", 2, *FAST, "--workers", 1, "--out", out).exit_code == 0
    r = invoke("bench", world_file, "-c", "apf,ebapf", "--seeds", 3, *FAST, "--workers", 1, "--out", out, "--resume")
    assert r.exit_code == 0, r.output
    assert "2 of 6 episodes already" in r.stderr and "running 4" in r.stderr
    rows = read_csv(out)
    assert len(rows) == 6 and len({(x["controller"], x["seed"]) for x in rows}) == 6
    r = invoke("bench", world_file, "-c", "apf,ebapf", "--seeds", 3, *FAST, "--workers", 1, "--out", out, "--resume")
    assert "running 0" in r.stderr and len(read_csv(out)) == 6


def test_bench_error_rows_do_not_stop_the_sweep(tmp_path, world_file):
    out = tmp_path / "r.csv"
    r = invoke("bench", world_file, "-c", f"apf,{CRASH}", "--seeds", 2, *FAST, "--workers", 1, "--out", out)
    assert r.exit_code == 0
    errors = [x["error"] for x in read_csv(out) if x["controller"] == CRASH]
    assert errors == ["RuntimeError: boom at step 10"] * 2
    assert "2 episode(s) raised" in r.stderr


def test_bench_refuses_to_overwrite_results(tmp_path, world_file):
    out = tmp_path / "r.csv"
    out.write_text("precious\n")
    r = invoke("bench", world_file, "-c", "apf", "--seeds", 1, *FAST, "--workers", 1, "--out", out)
    assert r.exit_code == 2 and "--resume" in r.stderr
    assert out.read_text() == "precious\n"
    r = invoke("bench", world_file, "-c", "apf", "--seeds", 1, *FAST, "--workers", 1, "--out", out, "--force")
    assert r.exit_code == 0 and len(read_csv(out)) == 1


@pytest.mark.parametrize(("args", "fragment"), [
    (["nowhere.toml"], "nowhere.toml"),
    (["{world}", "-c", "apf,nope"], "unknown controller 'nope'"),
    (["{world}", "--set", "kr_typo=1"], "kr_typo: unknown parameter"),
    (["{world}", "--set", "kr=abc"], "kr: expected float"),
    (["{world}", "--grid", "kr"], "--grid 'kr': expected KEY=V1,V2"),
    (["{world}", "--grid", "kr=1,2", "--set", "kr=3"], "--grid kr: also given with --set"),
    (["{world}", "--out", "{tmp}/missing/r.csv"], "missing does not exist"),
    (["--suite", "papers"], "unknown suite"),
    (["{world}", "--backend", "dask"], "--backend 'dask'"),
    (["{world}", "--address", "ray://x:10001"], "--address: only with --backend ray"),
    (["{world}", "--resume", "--force"], "choose one"),
])
def test_bench_bad_input_exits_2_and_writes_nothing(tmp_path, world_file, monkeypatch, args, fragment):
    monkeypatch.chdir(tmp_path)
    args = [a.format(world=world_file, tmp=tmp_path) for a in args]
    r = invoke("bench", *args, "--workers", 1)
    assert r.exit_code == 2
    assert fragment in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["tiny.toml"]


def test_bench_missing_extras_exit_2(tmp_path, world_file, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(bench.backends, "ray_available", lambda: False)
    monkeypatch.setattr(bench.plot, "plot_available", lambda: False)
    r = invoke("bench", world_file, "--backend", "ray")
    assert r.exit_code == 2 and "pip install 'ebapf_sim[ray]'" in r.stderr
    r = invoke("bench", world_file, "--plot", "p.png")
    assert r.exit_code == 2 and "pip install 'ebapf_sim[plot]'" in r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["tiny.toml"]


def test_bench_suite_uses_the_local_worlds_dir(tmp_path, monkeypatch):
    (tmp_path / "worlds").mkdir()
    (tmp_path / "worlds" / "paper_tiny.toml").write_text(tiny_world("paper-tiny").to_toml())
    (tmp_path / "worlds" / "gen_skip.toml").write_text(tiny_world("gen-skip").to_toml())
    (tmp_path / "worlds" / "trap.toml").write_text(tiny_world("trap").to_toml())
    monkeypatch.chdir(tmp_path)
    r = invoke("bench", "--suite", "paper", "-c", "apf", "--seeds", 1, *FAST, "--workers", 1)
    assert r.exit_code == 0, r.output
    assert [x["world"] for x in read_csv(tmp_path / "results.csv")] == ["paper-tiny"]
    r = invoke("bench", "-c", "apf", "--seeds", 1, *FAST, "--workers", 1, "--out", "all.csv")  # default: all
    assert sorted(x["world"] for x in read_csv(tmp_path / "all.csv")) == ["paper-tiny", "trap"]


def test_bench_plot(tmp_path, world_file):
    pytest.importorskip("matplotlib")
    png = tmp_path / "p.png"
    r = invoke("bench", world_file, "-c", "apf,ebapf", "--seeds", 1, *FAST, "--workers", 1,
               "--out", tmp_path / "r.csv", "--plot", png)
    assert r.exit_code == 0, r.output
    assert png.read_bytes()[:4] == b"\x89PNG"


# --- compare -------------------------------------------------------------------------------------------


def test_compare_table_and_json(world_file):
    r = invoke("compare", world_file, "-c", "apf,ebapf", "--seeds", 2, *FAST)
    assert r.exit_code == 0, r.output
    assert "tiny-trap" in r.stdout and "0/2" in r.stdout
    title, rows = r.stdout.splitlines()[0], [line.split()[0] for line in r.stdout.splitlines()[4:6]]
    assert title.strip().endswith('· {"max_steps":300}') and rows == ["apf", "ebapf"]  # overrides all share: once
    r = invoke("compare", world_file, "-c", "apf,ebapf", "--seeds", 1, *FAST, "--set", "sigma_deg=20")
    assert [line.split()[0] + " " + line.split()[1] for line in r.stdout.splitlines()[4:6]] == [
        "apf {\"max_steps\":300}", "ebapf {\"max_steps\":300,\"sigma_deg\":20.0}"], r.stdout
    r = invoke("compare", world_file, "-c", "apf,ebapf", "--seeds", 2, *FAST, "--json")
    doc = json.loads(r.stdout)
    assert [s["controller"] for s in doc["summary"]] == ["apf", "ebapf"]
    assert doc["seeds"] == [0, 1] and len(doc["rows"]) == 4
    assert doc["summary"][0]["successes"] == 0 and doc["summary"][0]["mean_equilibria"] >= 1


def test_compare_record_puts_each_controller_under_its_root(tmp_path, world_file):
    from ebapf_sim.recording import read_recording

    rrd = tmp_path / "cmp.rrd"
    r = invoke("compare", world_file, "-c", "apf,ebapf", "--seeds", 2, *FAST, "--record", rrd, "--json")
    assert r.exit_code == 0, r.output
    rows = {(x["controller"], x["seed"]): x for x in json.loads(r.stdout)["rows"]}
    for c in ("apf", "ebapf"):
        data = read_recording(rrd, c)
        steps = rows[(c, 0)]["steps"]  # the first seed's run, step by step (plus the final pose at the goal)
        assert steps <= len(data.steps) <= steps + 1 and data.steps[0] == 0


def test_compare_bad_input(tmp_path, world_file):
    assert invoke("compare", "nowhere").exit_code == 2
    r = invoke("compare", world_file, "-c", "apf,zzz")
    assert r.exit_code == 2 and "unknown controller" in r.stderr
    r = invoke("compare", world_file, "--record", tmp_path / "missing" / "x.rrd")
    assert r.exit_code == 2 and "--record" in r.stderr
    r = invoke("compare", world_file, "--record", tmp_path / "x.txt")
    assert r.exit_code == 2 and not (tmp_path / "x.txt").exists()


# --- worlds generate -----------------------------------------------------------------------------------


def test_worlds_generate_writes_a_loadable_world_and_refuses_to_overwrite(tmp_path):
    from ebapf_sim.worldgen import generate_world

    out = tmp_path / "gen.toml"
    r = invoke("worlds", "generate", "--kind", "u-trap", "--seed", 3, "--size", 16, "--out", out)
    assert r.exit_code == 0, r.output
    w = load_world(out)
    expected = generate_world("u-trap", 3, size_m=16.0)
    assert w.name == expected.name and w.obstacles == expected.obstacles and w.bounds == expected.bounds
    before = out.read_text()
    r = invoke("worlds", "generate", "--kind", "maze", "--seed", 1, "--out", out)
    assert r.exit_code == 2 and "--force" in r.stderr and out.read_text() == before
    r = invoke("worlds", "generate", "--kind", "maze", "--seed", 1, "--out", out, "--force")
    assert r.exit_code == 0 and load_world(out).name == "gen-maze-1"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["gen.toml"]  # no temporary file left


@pytest.mark.parametrize(("args", "fragment"), [
    (["--kind", "spiral"], "--kind 'spiral'"),
    (["--kind", "maze", "--size", "2"], "size"),
    (["--kind", "maze", "--out", "{tmp}/missing/x.toml"], "--out"),
])
def test_worlds_generate_bad_input(tmp_path, args, fragment):
    args = [a.format(tmp=tmp_path) for a in args]
    if "--out" not in args:
        args += ["--out", str(tmp_path / "x.toml")]
    r = invoke("worlds", "generate", *args)
    assert r.exit_code == 2 and fragment in r.stderr
    assert not list(tmp_path.iterdir())


def test_paper_worlds_exist_for_the_paper_suite():
    assert [p.name for p in bench.suite_files("paper", WORLDS)][:2] == ["paper_collinear.toml", "paper_complex.toml"]


def test_bench_ray_that_cannot_start_exits_2_and_writes_nothing(tmp_path, world_file, monkeypatch):
    ray = pytest.importorskip("ray")

    def refuse(*args, **kwargs):
        raise ConnectionError("no cluster here")

    monkeypatch.setattr(ray, "init", refuse)
    monkeypatch.chdir(tmp_path)
    r = invoke("bench", world_file, "--backend", "ray", "--address", "10.0.0.1:6379")
    assert r.exit_code == 2
    assert "could not connect to 10.0.0.1:6379: no cluster here" in r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["tiny.toml"]
