"""`ebapf compare`, `ebapf bench` and `ebapf worlds generate` through typer's CliRunner."""

from __future__ import annotations

import csv
import json
import os
import stat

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
    out.write_text("precious\n")  # someone else's file: not called results, and no --resume hint
    r = invoke("bench", world_file, "-c", "apf", "--seeds", 1, *FAST, "--workers", 1, "--out", out)
    assert r.exit_code == 2 and r.stderr.strip().splitlines() == [
        f"error: --out {out}: not the result file of a sweep (its header is 'precious'); not overwritten: give "
        "another --out, or --force to overwrite it"]
    assert out.read_text() == "precious\n" and not bench.jsonl_path(out).exists()
    r = invoke("bench", world_file, "-c", "apf", "--seeds", 1, *FAST, "--workers", 1, "--out", out, "--force")
    assert r.exit_code == 0 and len(read_csv(out)) == 1
    before = out.read_bytes()  # results now: continue them or overwrite them
    r = invoke("bench", world_file, "-c", "apf", "--seeds", 1, *FAST, "--workers", 1, "--out", out)
    assert r.exit_code == 2 and r.stderr.strip().splitlines() == [
        f"error: --out: {out} already holds results; continue it with --resume or overwrite it with --force"]
    assert out.read_bytes() == before


def test_bench_resume_says_which_file_it_read(tmp_path, world_file):
    out = tmp_path / "r.csv"
    args = ("bench", world_file, "-c", "apf", "--seeds", 2, *FAST, "--workers", 1, "--out", out, "--resume")
    assert invoke(*args[:-1]).exit_code == 0
    out.unlink()  # the rows are only in r.jsonl
    r = invoke(*args)
    assert r.exit_code == 0 and f"resume: 2 of 2 episodes already done (read from {bench.jsonl_path(out)}); " \
        "running 0" in r.stderr and len(read_csv(out)) == 2
    bench.jsonl_path(out).unlink()  # the rows are only in r.csv
    r = invoke(*args)
    assert r.exit_code == 0 and f"(read from {out}); running 0" in r.stderr and bench.jsonl_path(out).exists()


def test_bench_resume_keeps_the_result_files_modes(tmp_path, world_file):
    out = tmp_path / "r.csv"
    args = ("bench", world_file, "-c", "apf", *FAST, "--workers", 1, "--out", out)
    assert invoke(*args, "--seeds", 1).exit_code == 0
    out.chmod(0o644)
    bench.jsonl_path(out).chmod(0o664)
    r = invoke(*args, "--seeds", 2, "--resume")
    assert r.exit_code == 0 and len(read_csv(out)) == 2, r.output
    assert stat.S_IMODE(out.stat().st_mode) == 0o644 and stat.S_IMODE(bench.jsonl_path(out).stat().st_mode) == 0o664


@pytest.mark.parametrize("columns", ["drop error", "swap seed steps"])
def test_bench_resume_refuses_a_csv_with_another_header(tmp_path, world_file, columns):
    out = tmp_path / "r.csv"
    assert invoke("bench", world_file, "-c", "apf", "--seeds", 1, *FAST, "--workers", 1, "--out", out).exit_code == 0
    bench.jsonl_path(out).unlink()
    with out.open(newline="") as f:
        lines = list(csv.reader(f))
    if columns == "drop error":
        i = lines[0].index("error")
        lines = [line[:i] + line[i + 1:] for line in lines]
        fragment = "its header has no error column"
    else:
        i, j = lines[0].index("seed"), lines[0].index("steps")
        for line in lines:
            line[i], line[j] = line[j], line[i]
        fragment = "its header has the result columns in another order"
    with out.open("w", newline="") as f:
        csv.writer(f, lineterminator="\n").writerows(lines)
    before = out.read_bytes()
    r = invoke("bench", world_file, "-c", "apf", "--seeds", 1, *FAST, "--workers", 1, "--out", out, "--resume")
    assert r.exit_code == 2 and r.stderr.strip().splitlines() == [
        f"error: --out {out}: not the result file of a sweep ({fragment}); not overwritten: give another --out, "
        "or --force to overwrite it"]
    assert out.read_bytes() == before and not bench.jsonl_path(out).exists()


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
    r = invoke("bench", world_file, "-c", "apf", "--seeds", 1, *FAST, "--workers", 1,
               "--out", tmp_path / "r2.csv", "--plot", tmp_path / "bare")
    assert r.exit_code == 0, r.output
    assert (tmp_path / "bare.png").read_bytes()[:4] == b"\x89PNG" and f"plot: {tmp_path / 'bare.png'}" in r.stdout


@pytest.mark.parametrize(("plot", "fragment"), [
    ("p.txt", "--plot p.txt: matplotlib cannot write .txt files (supported formats: "),
    ("x.jsonl", "--plot x.jsonl: matplotlib cannot write .jsonl files (supported formats: "),
    ("r.jsonl", "--plot r.jsonl: the same file as r.jsonl, the JSON Lines file of --out r.csv; the plot would "
                "overwrite the results (give another --plot)"),
    ("r.csv", "--plot r.csv: the same file as --out r.csv; the plot would overwrite the results"),
    ("q", "--plot: q.png: is a directory, expected a file path"),  # the file a bare name is written to
    ("nodir/p.png", "--plot: nodir/p.png: directory nodir does not exist"),
])
def test_bench_bad_plot_path_exits_2_before_the_sweep(tmp_path, world_file, monkeypatch, plot, fragment):
    pytest.importorskip("matplotlib")
    monkeypatch.chdir(tmp_path)
    (tmp_path / "q.png").mkdir()
    r = invoke("bench", world_file, "-c", "apf", "--seeds", 1, *FAST, "--workers", 1, "--out", "r.csv", "--plot", plot)
    lines = r.stderr.strip().splitlines()
    assert r.exit_code == 2 and len(lines) == 1 and lines[0].startswith(f"error: {fragment}"), r.stderr
    if "formats" in fragment:
        assert all(f in lines[0] for f in ("pdf", "png", "svg"))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["q.png", "tiny.toml"]  # no episode ran, nothing written


def test_bench_plot_cannot_overwrite_the_results(tmp_path, world_file, monkeypatch):
    pytest.importorskip("matplotlib")
    monkeypatch.chdir(tmp_path)
    args = ("bench", world_file, "-c", "apf", "--seeds", 1, *FAST, "--workers", 1, "--out", "res.png")
    r = invoke(*args, "--plot", "res.png")
    assert r.exit_code == 2 and r.stderr.strip().splitlines() == [
        "error: --plot res.png: the same file as --out res.png; the plot would overwrite the results (give another "
        "--plot)"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["tiny.toml"]
    assert invoke(*args).exit_code == 0
    before = (tmp_path / "res.png").read_bytes(), (tmp_path / "res.jsonl").read_bytes()
    (tmp_path / "sub").mkdir()
    for plot in ("./res.png", "sub/../res.png", str(tmp_path / "res.png"), "res.jsonl"):
        r = invoke(*args, "--resume", "--plot", plot)
        assert r.exit_code == 2 and len(r.stderr.strip().splitlines()) == 1 and "the same file as" in r.stderr
        assert "--plot" in r.stderr and "--out res.png" in r.stderr
    assert ((tmp_path / "res.png").read_bytes(), (tmp_path / "res.jsonl").read_bytes()) == before


def _note_every_world(monkeypatch):
    import ebapf_sim.cli.common

    monkeypatch.setattr(ebapf_sim.cli.common, "OPTIMAL_NOTE_VERTICES", 0)  # the tiny world is "big"


@pytest.mark.parametrize("args", [("--set", "kv=-1"), ("--set", "kr_typo=1"), ("-c", "apf,zzz"),
                                  ("--record", "x.txt")])
def test_compare_bad_input_is_one_line_even_for_a_big_world(tmp_path, world_file, monkeypatch, args):
    _note_every_world(monkeypatch)
    monkeypatch.chdir(tmp_path)
    r = invoke("compare", world_file, "--seeds", 1, *args)
    assert r.exit_code == 2 and len(r.stderr.strip().splitlines()) == 1 and r.stderr.startswith("error: "), r.stderr
    r = invoke("compare", world_file, "-c", "apf", "--seeds", 1, *FAST)
    assert r.exit_code == 0 and "note: tiny-trap has " in r.stderr  # a good command still says it
    assert sorted(p.name for p in tmp_path.iterdir()) == ["tiny.toml"]


@pytest.mark.parametrize("args", [("--set", "kv=-1"), ("--grid", "kr"), ("--plot", "p.txt"), ("--backend", "dask"),
                                  ("--resume", "--force"), ("--out", "missing/r.csv")])
def test_bench_bad_input_is_one_line_even_for_a_big_world(tmp_path, world_file, monkeypatch, args):
    pytest.importorskip("matplotlib")
    _note_every_world(monkeypatch)
    monkeypatch.chdir(tmp_path)
    r = invoke("bench", world_file, world_file, "--seeds", 1, "--workers", 1, *args)  # the note would be said twice
    assert r.exit_code == 2 and len(r.stderr.strip().splitlines()) == 1 and r.stderr.startswith("error: "), r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["tiny.toml"]
    r = invoke("bench", world_file, "-c", "apf", "--seeds", 1, *FAST, "--workers", 1)
    assert r.exit_code == 0 and "note: tiny-trap has " in r.stderr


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


def test_worlds_generate_writes_files_with_the_umask_mode(tmp_path):
    old = os.umask(0o002)
    try:
        assert invoke("worlds", "generate", "--kind", "maze", "--seed", 1, "--out", tmp_path / "g.toml").exit_code == 0
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "g.toml").stat().st_mode) == 0o664  # not mkstemp's 0o600
    (tmp_path / "g.toml").chmod(0o640)
    assert invoke("worlds", "generate", "--kind", "maze", "--seed", 2, "--out", tmp_path / "g.toml",
                  "--force").exit_code == 0
    assert stat.S_IMODE((tmp_path / "g.toml").stat().st_mode) == 0o640  # the mode of the file it replaced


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
    r = invoke("bench", world_file, "--backend", "ray", "--address", "auto")
    assert r.exit_code == 2
    assert "could not connect to auto: no cluster here" in r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["tiny.toml"]


def test_bench_refuses_at_once_an_address_nobody_answers_at(tmp_path, world_file, monkeypatch):
    """Ray itself would retry a dead address for a minute or more, printing its own warnings."""
    import socket

    pytest.importorskip("ray")
    with socket.socket() as s:  # a port nobody listens on (bound, then closed)
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    monkeypatch.chdir(tmp_path)
    for address in (f"127.0.0.1:{port}", f"ray://127.0.0.1:{port}"):
        r = invoke("bench", world_file, "--backend", "ray", "--address", address)
        assert r.exit_code == 2 and r.stderr.strip() == f"error: --address {address}: no Ray cluster answers there " \
                                                        "(Connection refused)", r.stderr
    r = invoke("bench", world_file, "--backend", "ray", "--address", "not an address")
    assert r.exit_code == 2 and "--address 'not an address': expected HOST:PORT" in r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["tiny.toml"]
