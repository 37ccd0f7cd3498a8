"""Benchmark sweeps: statistics, planning, result files, resume, error rows, parallel and Ray backends."""

from __future__ import annotations

import csv
import json
import multiprocessing
import os
import stat
import time
from pathlib import Path

import pytest

from ebapf_sim import bench
from ebapf_sim.bench.stats import summarize, summarize_group, wilson_interval
from ebapf_sim.controllers import ApfController, ParamError, controller_names, register
from ebapf_sim.controllers import registry as _registry
from ebapf_sim.world import world_from_dict

FAST = {"max_steps": 300}
CRASH = "test_crash_at_10"
DIE = "test_die_at_10"


def tiny_world(name: str = "tiny-trap"):
    """10 x 6 m, a disc on the start-goal line: APF stalls after ~100 steps, EB-APF gets through."""
    return world_from_dict({"name": name, "bounds": [0.0, 0.0, 10.0, 6.0], "robot": {"start": [1.0, 3.0]},
                            "goal": {"position": [9.0, 3.0]},
                            "obstacles": [{"circle": {"center": [5.0, 3.0], "radius": 0.6}}]})


class CrashAt10(ApfController):
    """Raises at step 10 (an episode that crashes)."""

    name = CRASH

    def act(self, obs):
        if obs.step == 10:
            raise RuntimeError("boom at step 10")
        return super().act(obs)


class DieAt10(ApfController):
    """Kills its own process at step 10 (a worker that dies: segfault, OOM killer)."""

    name = DIE

    def act(self, obs):
        if obs.step == 10:
            os._exit(3)
        return super().act(obs)


@pytest.fixture(scope="module", autouse=True)
def test_controllers():
    """Register the crashing controllers for this module only (forked workers inherit them)."""
    for name, cls in ((CRASH, CrashAt10), (DIE, DieAt10)):
        if name not in controller_names():
            register(name, cls)
    yield
    for name in (CRASH, DIE):
        _registry._REGISTRY.pop(name, None)


def sweep(tasks, **kw):
    with bench.open_sweep(tasks, **kw) as per_task:
        return sorted((row for rows in per_task for row in rows), key=bench.row_key)


# --- statistics ----------------------------------------------------------------------------------------


@pytest.mark.parametrize(("k", "n", "low", "high"), [
    (0, 20, 0.0, 0.16112516),        # statsmodels proportion_confint(0, 20, method="wilson")
    (20, 20, 0.83887484, 1.0),
    (10, 20, 0.29929801, 0.70070199),
    (1, 10, 0.01787621, 0.40415003),
    (7, 9, 0.45258897, 0.93677489),
])
def test_wilson_interval_known_values(k, n, low, high):
    lo, hi = wilson_interval(k, n)
    assert lo == pytest.approx(low, abs=1e-7)
    assert hi == pytest.approx(high, abs=1e-7)


def test_wilson_interval_edges():
    assert wilson_interval(0, 0) == (0.0, 1.0)
    lo, hi = wilson_interval(3, 10, z=1.0)
    assert lo < 0.3 < hi
    with pytest.raises(ValueError):
        wilson_interval(5, 4)
    with pytest.raises(ValueError):
        wilson_interval(-1, 4)


def _row(seed, reached, path, steps, contacts=0, error=None, **kw):
    return {"world": "w", "controller": "c", "seed": seed, "params": "{}", "reached_goal": reached,
            "path_length_m": path, "optimal_length_m": 10.0, "steps": steps, "collisions": contacts,
            "equilibria": 1, "sources_injected": 0, "wall_time_s": 0.5, "error": error, **kw}


def test_summary_medians_cover_successes_and_rates_cover_finished_episodes():
    rows = [_row(0, True, 12.0, 100), _row(1, True, 14.0, 300, contacts=2), _row(2, False, 3.0, 50),
            _row(3, None, None, None, error="RuntimeError: boom")]
    s = summarize_group("w", "c", "{}", rows)
    assert (s.episodes, s.errors, s.successes) == (3, 1, 2)
    assert s.success_rate == pytest.approx(2 / 3)
    assert (s.ci_low, s.ci_high) == wilson_interval(2, 3)
    assert s.median_path_m == pytest.approx(13.0)  # the stalled 3 m run does not count
    assert s.median_ratio == pytest.approx(1.3)
    assert s.median_steps == pytest.approx(200)
    assert s.contact_share == pytest.approx(1 / 3)
    assert s.mean_contacts == pytest.approx(2 / 3)
    assert summarize(rows) == [s]


def test_a_fleets_rows_are_one_episode_and_rows_of_one_robot_are_each_their_own():
    fleet = [_row(0, True, 12.0, 100, robot=0), _row(0, False, 3.0, 400, robot=1),
             _row(1, True, 11.0, 90, robot=0), _row(1, True, 13.0, 120, robot=1)]
    s = summarize(fleet)[0]
    assert (s.episodes, s.successes, s.median_steps) == (2, 1, 120)  # seed 0 fails: robot 1 did not arrive
    alone = [_row(0, True, 12.0, 100, robot=0), _row(0, False, 3.0, 50, robot=0)]  # two worlds, one name
    s = summarize(alone)[0]
    assert (s.episodes, s.successes, s.median_ratio) == (2, 1, pytest.approx(1.2))


def test_summary_of_only_errors():
    s = summarize_group("w", "c", "{}", [_row(0, None, None, None, error="X: y")])
    assert (s.episodes, s.errors, s.success_rate, s.median_ratio, s.contact_share) == (0, 1, None, None, None)


# --- planning ------------------------------------------------------------------------------------------


def test_param_sets_grid_product():
    sets = bench.param_sets({"kr": "1"}, {"source_offset_m": ["0.5", "1"], "sigma_deg": ["10", "20", "30"]})
    assert len(sets) == 6
    assert sets[0] == {"kr": "1", "source_offset_m": "0.5", "sigma_deg": "10"}
    assert sets[-1] == {"kr": "1", "source_offset_m": "1", "sigma_deg": "30"}
    assert bench.param_sets({}, {}) == [{}]
    with pytest.raises(bench.BenchError, match="also given with --set"):
        bench.param_sets({"source_offset_m": "1"}, {"source_offset_m": ["2"]})
    with pytest.raises(bench.BenchError, match="--grid R: also given with --set"):  # under its alias
        bench.param_sets({"source_offset_m": "1"}, {"R": ["2"]})


def test_plan_applies_keys_only_where_they_exist_and_dedupes():
    w = tiny_world()
    tasks = bench.plan_tasks([w], ["apf", "ebapf"], [0, 1],
                             bench.param_sets(FAST, {"source_offset_m": ["0.8", "1.0"]}), optimal=False)
    # apf has no source_offset_m: it runs once per seed, ebapf once per seed and value
    assert sorted((t.controller, t.params) for t in tasks if t.seed == 0) == [
        ("apf", '{"max_steps":300}'), ("ebapf", '{"max_steps":300,"source_offset_m":0.8}'),
        ("ebapf", '{"max_steps":300,"source_offset_m":1.0}')]
    assert len({t.key for t in tasks}) == len(tasks) == 6


def test_plan_canonical_values_and_bad_input():
    w = tiny_world()
    a = bench.plan_tasks([w], ["ebapf"], [0], [{"kr": "2"}], optimal=False)
    b = bench.plan_tasks([w], ["ebapf"], [0], [{"kr": 2.0}], optimal=False)
    assert a[0].key == b[0].key
    with pytest.raises(ParamError, match="unknown parameter"):
        bench.plan_tasks([w], ["apf", "ebapf"], [0], [{"kr_typo": "1"}], optimal=False)
    with pytest.raises(ParamError, match="expected float"):
        bench.plan_tasks([w], ["apf"], [0], [{"kr": "abc"}], optimal=False)
    with pytest.raises(ParamError, match="unknown controller"):
        bench.plan_tasks([w], ["apff"], [0], optimal=False)
    other = world_from_dict({"name": "tiny-trap", "bounds": [0.0, 0.0, 10.0, 6.0], "robot": {"start": [1.0, 3.0]},
                             "goal": {"position": [9.0, 2.0]}})
    with pytest.raises(bench.BenchError, match="two different worlds"):
        bench.plan_tasks([w, other], ["apf"], [0], optimal=False)


def test_plan_computes_the_optimum_once_per_world():
    tasks = bench.plan_tasks([tiny_world()], ["apf", "ebapf"], [0, 1, 2], [FAST])
    assert len({t.optimal_length_m for t in tasks}) == 1
    assert tasks[0].optimal_length_m == pytest.approx(8.18, abs=0.05)


def test_suite_files(tmp_path):
    for name in ("paper_b.toml", "paper_a.toml", "trap.toml", "gen_u-trap_1.toml", "notes.txt"):
        (tmp_path / name).write_text("")
    (tmp_path / "paper_people.toml").write_text("name = 'p'\n\n[[movers]]\n")
    (tmp_path / "fleet.toml").write_text("name = 'f'\n  [[robots]]  # two robots\n")
    names = {s: [p.name for p in bench.suite_files(s, tmp_path)] for s in bench.SUITES}
    assert names == {"paper": ["paper_a.toml", "paper_b.toml"], "traps": ["trap.toml"],
                     "moving": ["fleet.toml", "paper_people.toml"],
                     "all": ["paper_a.toml", "paper_b.toml", "trap.toml", "fleet.toml", "paper_people.toml"]}
    with pytest.raises(bench.BenchError, match="did you mean 'paper'"):
        bench.suite_files("papers", tmp_path)
    with pytest.raises(bench.BenchError, match="no worlds directory"):
        bench.suite_files("all", tmp_path / "missing")


# --- running -------------------------------------------------------------------------------------------


def test_a_crashing_episode_becomes_an_error_row():
    w = tiny_world()
    tasks = bench.plan_tasks([w], [CRASH, "apf"], [0], [FAST], optimal=False)
    rows = {r["controller"]: r for r in sweep(tasks, workers=1)}
    bad = rows[CRASH]
    assert bad["error"] == "RuntimeError: boom at step 10"
    assert (bad["world"], bad["seed"], bad["params"]) == ("tiny-trap", 0, '{"max_steps":300}')
    assert bad["steps"] is None and bad["reached_goal"] is None
    assert rows["apf"]["error"] is None and rows["apf"]["outcome"] == "stalled"


def test_two_workers_give_the_serial_rows():
    tasks = bench.plan_tasks([tiny_world()], ["apf", "ebapf", CRASH], [0, 1, 2], [FAST])
    serial = [bench.comparable(r) for r in sweep(tasks, workers=1)]
    parallel = [bench.comparable(r) for r in sweep(tasks, workers=2)]
    assert parallel == serial
    assert len(serial) == 9
    assert sum(r["error"] is not None for r in serial) == 3


def test_a_dying_worker_costs_only_its_own_episode():
    tasks = bench.plan_tasks([tiny_world()], ["apf", DIE, "ebapf"], [0, 1], [FAST], optimal=False)
    rows = sweep(tasks, workers=2)
    assert len(rows) == len(tasks)
    errors = {(r["controller"], r["seed"]): r["error"] for r in rows if r["error"]}
    assert set(errors) == {(DIE, 0), (DIE, 1)}
    assert all("worker process died" in e for e in errors.values())
    serial = {bench.row_key(r): bench.comparable(r) for r in sweep([t for t in tasks if t.controller != DIE])}
    assert all(bench.comparable(r) == serial[bench.row_key(r)] for r in rows if r["controller"] != DIE)


def test_interrupt_stops_the_workers():
    tasks = bench.plan_tasks([tiny_world()], ["ebapf"], range(6), [FAST], optimal=False)
    seen = []

    def consume_one():
        with bench.open_sweep(tasks, workers=2) as rows:
            for row in rows:
                seen.append(row)
                raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        consume_one()
    assert len(seen) == 1
    deadline = time.monotonic() + 5.0  # a worker the pool was starting as it shut down may need a moment
    while [p for p in multiprocessing.active_children() if p.is_alive()] and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not [p for p in multiprocessing.active_children() if p.is_alive()]


@pytest.mark.ray
def test_ray_gives_the_local_rows():
    pytest.importorskip("ray")
    tasks = bench.plan_tasks([tiny_world()], ["apf", "ebapf"], [0, 1], [FAST])
    local = [bench.comparable(r) for r in sweep(tasks, workers=2)]
    remote = [bench.comparable(r) for r in sweep(tasks, workers=2, backend="ray")]
    assert remote == local


# --- result files and resume ---------------------------------------------------------------------------


def _rows_for(tasks):
    return sweep(tasks, workers=1)


def test_writer_streams_whole_lines_to_csv_and_jsonl(tmp_path):
    out = tmp_path / "r.csv"
    tasks = bench.plan_tasks([tiny_world()], ["apf", CRASH], [0], [FAST], optimal=False)
    with bench.ResultWriter(out) as writer:
        for row in _rows_for(tasks):
            writer.write(row)
            assert out.read_text().endswith("\n")  # flushed, whole line
    lines = out.read_text().splitlines()
    assert lines[0].split(",") == list(bench.ROW_FIELDS)
    assert len(lines) == 3
    jl = [json.loads(x) for x in bench.jsonl_path(out).read_text().splitlines()]
    assert [r["controller"] for r in jl] == ["apf", CRASH] or [r["controller"] for r in jl] == [CRASH, "apf"]
    assert set(jl[0]) == set(bench.ROW_FIELDS)
    assert bench.read_rows(out) == [{k: r[k] for k in bench.ROW_FIELDS} for r in jl]


def test_resume_keeps_finished_rows_and_drops_errors_and_partial_lines(tmp_path):
    out = tmp_path / "r.csv"
    tasks = bench.plan_tasks([tiny_world()], ["apf", CRASH], [0, 1], [FAST], optimal=False)
    with bench.ResultWriter(out) as writer:
        for row in _rows_for(tasks[:3]):  # apf 0, apf 1, crash 0 (an error row)
            writer.write(row)
    with bench.jsonl_path(out).open("a") as f:
        f.write('{"world": "tiny-trap", "controller": "apf", "se')  # a sweep killed mid-line
    kept = bench.resume(out)
    assert sorted((r["controller"], r["seed"]) for r in kept) == [("apf", 0), ("apf", 1)]
    done = {bench.row_key(r) for r in kept}
    todo = [t for t in tasks if t.key not in done]
    assert [(t.controller, t.seed) for t in todo] == [(CRASH, 0), (CRASH, 1)]  # error rows run again
    # both files now hold exactly the kept rows; appending the rest gives one row per task
    with bench.ResultWriter(out, append=True) as writer:
        for row in _rows_for(todo):
            writer.write(row)
    final = bench.read_rows(out)
    assert sorted(bench.row_key(r) for r in final) == sorted(t.key for t in tasks)
    csv_lines = out.read_text().splitlines()
    assert len(csv_lines) == 1 + len(tasks)
    assert csv_lines.count(csv_lines[0]) == 1  # one header


def test_resume_from_the_csv_alone(tmp_path):
    out = tmp_path / "r.csv"
    tasks = bench.plan_tasks([tiny_world()], ["apf"], [0, 1], [FAST])
    rows = _rows_for(tasks)
    with bench.ResultWriter(out) as writer:
        for row in rows:
            writer.write(row)
    bench.jsonl_path(out).unlink()
    back = sorted(bench.read_rows(out), key=bench.row_key)
    assert back == [{k: r[k] for k in bench.ROW_FIELDS} for r in rows]  # types survive the CSV
    assert len(bench.resume(out)) == 2
    assert bench.jsonl_path(out).exists()


def test_check_out_path(tmp_path):
    out = tmp_path / "r.csv"
    bench.check_out_path(out, resume=False, force=False)
    out.write_text("x\n")
    for resume in (False, True):  # "x" is no result header: not called results, with or without --resume
        with pytest.raises(bench.BenchError, match=r"not the result file of a sweep \(its header is 'x'\); "
                                                   "not overwritten: give another --out, or --force"):
            bench.check_out_path(out, resume=resume, force=False)
    out.write_text(",".join(bench.ROW_FIELDS) + "\n")
    with pytest.raises(bench.BenchError, match="r.csv already holds results; continue it with --resume"):
        bench.check_out_path(out, resume=False, force=False)
    bench.check_out_path(out, resume=True, force=False)
    bench.check_out_path(out, resume=False, force=True)
    out.unlink()
    bench.jsonl_path(out).write_text('{"a": 1}\n')  # the .jsonl name is someone else's file
    with pytest.raises(bench.BenchError, match=r"r.jsonl \(its JSON Lines file\) exists and holds no results; "
                                               "not overwritten"):
        bench.check_out_path(out, resume=False, force=False)
    bench.jsonl_path(out).write_text('{"world": "w", "controller": "apf", "seed": 0}\n')
    with pytest.raises(bench.BenchError, match="r.jsonl already holds results; continue it with --resume"):
        bench.check_out_path(out, resume=False, force=False)
    bench.jsonl_path(out).unlink()
    with pytest.raises(bench.BenchError, match="missing does not exist"):
        bench.check_out_path(tmp_path / "missing" / "r.csv", resume=False, force=False)
    with pytest.raises(bench.BenchError, match="name the .csv"):
        bench.check_out_path(tmp_path / "r.jsonl", resume=False, force=False)


REPO = Path(__file__).resolve().parent.parent
OLD_HEADERS = [  # what earlier versions wrote (the repository's results/*.csv hold both)
    "world,controller,seed,reached_goal,outcome,steps,sim_time_s,path_length_m,optimal_length_m,collisions,"
    "min_clearance_m,equilibria,sources_injected,wall_time_s,params,error",
    "world,controller,seed,reached_goal,outcome,steps,max_steps,sim_time_s,path_length_m,optimal_length_m,collisions,"
    "min_clearance_m,equilibria,sources_injected,wall_time_s,params,error",
]


def _swapped(fields, a, b):
    fields = list(fields)
    i, j = fields.index(a), fields.index(b)
    fields[i], fields[j] = fields[j], fields[i]
    return fields


def _first_line(path):
    with path.open() as f:
        return f.readline().rstrip("\n")


@pytest.mark.parametrize("header", [",".join(bench.ROW_FIELDS), *OLD_HEADERS,
                                    *sorted({_first_line(p) for p in (REPO / "results").glob("*.csv")})])
def test_check_csv_header_accepts_the_headers_this_tool_wrote(tmp_path, header):
    out = tmp_path / "r.csv"
    out.write_text(header + "\n")
    bench.check_csv_header(out)


@pytest.mark.parametrize(("fields", "fragment"), [
    ([k for k in bench.ROW_FIELDS if k != "error"], "its header has no error column"),
    ([k for k in bench.ROW_FIELDS if k not in ("error", "steps")], "its header has no steps, error columns"),
    (_swapped(bench.ROW_FIELDS, "seed", "steps"), "its header has the result columns in another order"),
    (_swapped(OLD_HEADERS[0].split(","), "seed", "steps"), "its header has the result columns in another order"),
    ([*bench.ROW_FIELDS, "note"], "its header has 'note': not a result column"),
    ([*bench.ROW_FIELDS, "seed"], "its header repeats a column"),
    ([k for k in bench.ROW_FIELDS if k != "max_steps"], "its header has no max_steps column"),  # never written
    ([*OLD_HEADERS[0].split(",")[:3], "robot", *OLD_HEADERS[0].split(",")[3:]],
     "its header mixes the columns of different versions"),
])
def test_resume_refuses_a_header_with_a_column_missing_added_or_moved(tmp_path, fields, fragment):
    out = tmp_path / "r.csv"
    row = bench.run_serial(bench.plan_tasks([tiny_world()], ["apf"], [0], [FAST], optimal=False))[0]
    with out.open("w", newline="") as f:
        csv.writer(f, lineterminator="\n").writerows([fields, ["" if row.get(k) is None else row[k] for k in fields]])
    before = out.read_bytes()
    with pytest.raises(bench.BenchError, match=rf"--out {out}: not the result file of a sweep \({fragment}\); "
                                               "not overwritten"):
        bench.check_out_path(out, resume=True, force=False)
    tasks = bench.plan_tasks([tiny_world()], ["apf"], [0, 1], [FAST], optimal=False)
    with pytest.raises(bench.BenchError, match=fragment):
        bench.run_sweep(tasks, out, resume=True)
    assert out.read_bytes() == before and not bench.jsonl_path(out).exists()


def test_resume_refuses_a_json_lines_file_that_holds_no_results(tmp_path):
    """A resume rewrites the .jsonl beside --out: one that is not a sweep's is refused, left as it is."""
    out = tmp_path / "r.csv"
    bench.jsonl_path(out).write_text('{"my": "notes"}\n')
    with pytest.raises(bench.BenchError, match=r"r\.jsonl \(its JSON Lines file\) holds no results; not resumed"):
        bench.check_out_path(out, resume=True, force=False)
    assert bench.jsonl_path(out).read_text() == '{"my": "notes"}\n' and not out.exists()


def test_write_atomic_keeps_the_mode_of_the_file_it_replaces(tmp_path):
    path = tmp_path / "w.txt"
    path.write_text("old")
    path.chmod(0o640)
    bench.write_atomic(path, "new")
    assert path.read_text() == "new" and stat.S_IMODE(path.stat().st_mode) == 0o640
    path.chmod(0o664)
    bench.write_atomic(path, "newer")
    assert stat.S_IMODE(path.stat().st_mode) == 0o664


@pytest.mark.parametrize("mask", [0o022, 0o027, 0o002])
def test_write_atomic_gives_a_new_file_the_umask_mode(tmp_path, mask):
    old = os.umask(mask)
    try:
        bench.write_atomic(tmp_path / "new.txt", "x")
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "new.txt").stat().st_mode) == 0o666 & ~mask
    assert [p.name for p in tmp_path.iterdir()] == ["new.txt"]  # no temporary file left


def test_resume_keeps_the_result_files_modes(tmp_path):
    out = tmp_path / "r.csv"
    tasks = bench.plan_tasks([tiny_world()], ["apf"], [0, 1], [FAST], optimal=False)
    bench.run_sweep(tasks[:1], out)
    out.chmod(0o644)
    bench.jsonl_path(out).chmod(0o640)
    bench.run_sweep(tasks, out, resume=True)
    assert len(bench.read_rows(out)) == 2
    assert stat.S_IMODE(out.stat().st_mode) == 0o644 and stat.S_IMODE(bench.jsonl_path(out).stat().st_mode) == 0o640


def test_plot_summary(tmp_path):
    pytest.importorskip("matplotlib")
    rows = [_row(0, True, 12.0, 100), _row(1, False, 3.0, 50)]
    rows += [dict(r, controller="d") for r in rows]
    path = tmp_path / "p.png"
    assert bench.plot_summary(summarize(rows), path) == path
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert bench.plot_summary(summarize(rows), tmp_path / "bare") == tmp_path / "bare.png"  # as matplotlib names it
    assert (tmp_path / "bare.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and not (tmp_path / "bare").exists()
    assert bench.plot_summary(summarize(rows), tmp_path / "p.svg") == tmp_path / "p.svg"
    assert b"<svg" in (tmp_path / "p.svg").read_bytes()[:400]


def test_check_plot_path(tmp_path):
    pytest.importorskip("matplotlib")
    out = tmp_path / "r.csv"
    assert bench.check_plot_path(tmp_path / "p.png", out=out) == tmp_path / "p.png"
    assert bench.check_plot_path(tmp_path / "p.PDF", out=out) == tmp_path / "p.PDF"
    assert bench.check_plot_path(tmp_path / "q", out=out) == tmp_path / "q.png"  # the file written
    for name in ("p.txt", "p.jsonl", "p.csv"):
        with pytest.raises(bench.BenchError, match=rf"--plot .*{name}: matplotlib cannot write \.{name[2:]} files "
                                                   r"\(supported formats: .*pdf, .*png, .*svg"):
            bench.check_plot_path(tmp_path / name, out=out)
    (tmp_path / "q.png").mkdir()
    with pytest.raises(bench.BenchError, match="--plot: .*q.png: is a directory"):
        bench.check_plot_path(tmp_path / "q", out=out)
    with pytest.raises(bench.BenchError, match="directory .*missing does not exist"):
        bench.check_plot_path(tmp_path / "missing" / "p.png", out=out)
    res = tmp_path / "res.png"
    with pytest.raises(bench.BenchError, match=r"--plot .*res.png: the same file as --out .*res.png; the plot would "
                                               r"overwrite the results \(give another --plot\)"):
        bench.check_plot_path(tmp_path / "sub" / ".." / "res.png", out=res)
    with pytest.raises(bench.BenchError, match="the same file as .*r.jsonl, the JSON Lines file of --out"):
        bench.check_plot_path(tmp_path / "r.jsonl", out=out)
    out.write_text("results")
    os.link(out, tmp_path / "hard.png")
    (tmp_path / "soft.png").symlink_to(out)
    for alias in ("hard.png", "soft.png"):
        with pytest.raises(bench.BenchError, match="the same file as --out"):
            bench.check_plot_path(tmp_path / alias, out=out)
    assert out.read_text() == "results"


# --- run_sweep: the result-file lifecycle --------------------------------------------------------------


def test_run_sweep_writes_rows_in_plan_order_and_resumes(tmp_path):
    out = tmp_path / "r.csv"
    first = bench.plan_tasks([tiny_world()], ["apf"], [0, 1], [FAST], optimal=False)
    starts, seen = [], []
    rows = bench.run_sweep(first, out, workers=1, on_start=lambda k, n: starts.append((k, n)), on_row=seen.append)
    assert starts == [(0, 2)] and len(seen) == 2
    assert [bench.row_key(r) for r in rows] == [t.key for t in first]
    assert sorted(bench.row_key(r) for r in bench.read_rows(out)) == sorted(t.key for t in first)
    with pytest.raises(bench.BenchError, match="--resume"):
        bench.run_sweep(first, out)
    plan = bench.plan_tasks([tiny_world()], ["apf", CRASH], [0, 1, 2], [FAST], optimal=False)
    starts.clear()
    rows = bench.run_sweep(plan, out, resume=True, workers=2, on_start=lambda k, n: starts.append((k, n)))
    assert starts == [(2, 4)]
    assert [bench.row_key(r) for r in rows] == [t.key for t in plan]
    assert [bench.comparable(r) for r in rows[:2]] == [bench.comparable(r) for r in bench.run_serial(first)]
    # on the next resume the error rows run again, the finished ones do not
    starts.clear()
    again = bench.run_sweep(plan, out, resume=True, on_start=lambda k, n: starts.append((k, n)))
    assert starts == [(3, 3)]  # apf 0..2 are kept; the three error rows run again
    assert len(bench.read_rows(out)) == len(plan) and len(out.read_text().splitlines()) == 1 + len(plan)
    assert [bench.comparable(r) for r in again] == [bench.comparable(r) for r in rows]
    rows = bench.run_sweep(first, out, force=True)
    assert len(bench.read_rows(out)) == 2


def test_run_sweep_writes_nothing_on_bad_options(tmp_path):
    out = tmp_path / "r.csv"
    out.write_text("precious\n")
    tasks = bench.plan_tasks([tiny_world()], ["apf"], [0], [FAST], optimal=False)
    for kw, fragment in (({"backend": "dask", "force": True}, "--backend 'dask'"),
                         ({"resume": True, "force": True}, "choose one"),
                         ({"address": "ray://x:1", "force": True}, "--address")):
        with pytest.raises(bench.BenchError, match=fragment):
            bench.run_sweep(tasks, out, **kw)
    assert out.read_text() == "precious\n" and not bench.jsonl_path(out).exists()


@pytest.mark.parametrize("header", OLD_HEADERS)
def test_resume_reads_a_csv_an_older_version_wrote(tmp_path, header):
    out = tmp_path / "old.csv"
    tasks = bench.plan_tasks([tiny_world()], ["apf"], [0, 1], [FAST], optimal=False)
    old_fields = header.split(",")
    row = bench.run_serial(tasks[:1])[0]
    with out.open("w", newline="") as f:
        writer = csv.writer(f, lineterminator="\n")
        writer.writerow(old_fields)
        writer.writerow(["" if row[k] is None else row[k] for k in old_fields])
    back = bench.read_rows(out)
    assert back == [{k: (row[k] if k in old_fields else None) for k in bench.ROW_FIELDS}]
    starts = []
    rows = bench.run_sweep(tasks, out, resume=True, on_start=lambda k, n: starts.append((k, n)))
    assert starts == [(1, 1)] and [r["seed"] for r in rows] == [0, 1]
    assert out.read_text().splitlines()[0].split(",") == list(bench.ROW_FIELDS)  # rewritten in the current format


def test_run_serial_passes_each_task_its_recorder():
    tasks = bench.plan_tasks([tiny_world()], ["apf", "ebapf"], [0, 1], [FAST], optimal=False)
    asked, seen = [], []

    def recorder_for(task):
        asked.append(task.key)

    rows = bench.run_serial(tasks, recorder_for=recorder_for, on_row=seen.append)
    assert asked == [t.key for t in tasks] and seen == rows
    assert [bench.row_key(r) for r in rows] == [t.key for t in tasks]
