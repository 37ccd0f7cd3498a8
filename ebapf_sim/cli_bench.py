"""The ``ebapf compare``, ``ebapf bench`` and ``ebapf worlds generate`` commands (thin: the logic is in
:mod:`ebapf_sim.bench` and :mod:`ebapf_sim.stats`). Importing this module attaches the commands to
``ebapf_sim.cli.app`` and ``ebapf_sim.cli.worlds_app``.
"""

from __future__ import annotations

import contextlib
import json
import os
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Annotated, Any

import typer
from rich import box
from rich.console import Console
from rich.table import Table

from ebapf_sim import bench
from ebapf_sim.cli import (
    REPO_WORLDS,
    BadInput,
    app,
    err,
    fail,
    open_world,
    out,
    parse_sets,
    sigterm_as_interrupt,
    worlds_app,
)
from ebapf_sim.controllers import ParamError, controller_class
from ebapf_sim.stats import GroupSummary, summarize
from ebapf_sim.world import WorldSpec

DEFAULT_CONTROLLERS = "apf,ebapf"

ControllersOpt = Annotated[str, typer.Option("--controllers", "-c", help="Comma-separated controller names "
                                             "(see `ebapf controllers`).")]
SeedsOpt = Annotated[int, typer.Option("--seeds", min=1, help="Episodes per controller (and world, parameter "
                                       "set): seeds SEED0 .. SEED0+N-1.")]
Seed0Opt = Annotated[int, typer.Option("--seed0", min=0, help="First seed.")]
SetOpt = Annotated[list[str] | None, typer.Option("--set", help="Parameter override KEY=VALUE (repeatable); a key "
                                                  "applies to every selected controller that has it.")]


# --- shared helpers ----------------------------------------------------------------------------------


def parse_controllers(spec: str) -> list[str]:
    """``"apf, ebapf"`` -> ``["apf", "ebapf"]`` (validated, duplicates dropped)."""
    names = list(dict.fromkeys(n.strip() for n in spec.split(",") if n.strip()))
    if not names:
        raise BadInput("--controllers: give at least one controller name")
    for n in names:
        controller_class(n)
    return names


def parse_grid(items: Sequence[str] | None) -> dict[str, list[str]]:
    """``["kr=1,2", "R=0.5,1"]`` -> ``{"kr": ["1", "2"], "R": ["0.5", "1"]}``; malformed items are bad input."""
    grid: dict[str, list[str]] = {}
    for item in items or []:
        key, sep, values = item.partition("=")
        vals = [v.strip() for v in values.split(",")]
        if not sep or not key.strip() or not all(vals):
            raise BadInput(f"--grid {item!r}: expected KEY=V1,V2,...")
        if key.strip() in grid:
            raise BadInput(f"--grid {key.strip()}: given twice")
        grid[key.strip()] = vals
    return grid


def worlds_dir() -> Path:
    """``./worlds`` if it exists, else the repository's ``worlds/``."""
    here = Path.cwd() / "worlds"
    return here if here.is_dir() else REPO_WORLDS


def _num(v: float | None, fmt: str = ".2f", none: str = "—") -> str:
    return none if v is None else format(v, fmt)


@contextlib.contextmanager
def _progress(total: int, label: str) -> Iterator[Callable[[dict[str, Any]], None]]:
    """A rich progress bar on a terminal's stderr; yields ``advance(row)`` (a no-op elsewhere)."""
    if not err.is_terminal:
        yield lambda row: None
        return
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                  TextColumn("[red]{task.fields[errors]}[/]"), TimeElapsedColumn(), TimeRemainingColumn(),
                  console=err, transient=True) as prog:
        task = prog.add_task(label, total=total, errors="")
        errors = 0

        def advance(row: dict[str, Any]) -> None:
            nonlocal errors
            errors += bool(row.get("error"))
            prog.update(task, advance=1, errors=f"{errors} errors" if errors else "")

        yield advance


def _print_table(table: Table) -> None:
    """Print a table to stdout; not cut to 80 columns when stdout is a file or a pipe."""
    if out.is_terminal:
        out.print(table)
    else:
        Console(width=200, highlight=False).print(table)


def _report_errors(rows: Sequence[dict[str, Any]]) -> None:
    failed = [r for r in rows if r.get("error")]
    if not failed:
        return
    err.print(f"warning: {len(failed)} episode(s) raised; their rows carry the error:", markup=False)
    for msg in list(dict.fromkeys(r["error"] for r in failed))[:3]:
        example = next(r for r in failed if r["error"] == msg)
        err.print(f"  {example['world']} · {example['controller']} · seed {example['seed']}: {msg}", markup=False,
                  soft_wrap=True)


# --- compare -----------------------------------------------------------------------------------------


@app.command()
def compare(
    world: Annotated[str, typer.Argument(help="World file (worlds/NAME.toml) or a world name.")],
    controllers: ControllersOpt = DEFAULT_CONTROLLERS,
    seeds: SeedsOpt = 10,
    seed0: Seed0Opt = 0,
    set_: SetOpt = None,
    record: Annotated[Path | None, typer.Option(help="Write one Rerun recording of each controller's first-seed "
                                                "run, each under its own entity root (/apf/..., /ebapf/...) "
                                                "('auto': WORLD_compare_seedN.rrd).")] = None,
    json_out: Annotated[bool, typer.Option("--json", help="Print exactly one JSON object (summary and rows).")
                        ] = False,
) -> None:
    """Run controllers side by side on one world with the same seeds and compare them."""
    try:
        w = open_world(world)
        names = parse_controllers(controllers)
        tasks = bench.plan_tasks([w], names, range(seed0, seed0 + seeds), [parse_sets(set_)])
        shared, rec_path = _open_shared_recording(record, w, seed0) if record is not None else (None, None)
    except (BadInput, ParamError, bench.BenchError) as exc:
        raise fail(str(exc)) from None

    rows: list[dict[str, Any]] = []
    try:
        with sigterm_as_interrupt(), _progress(len(tasks), "episodes") as advance:
            for t in tasks:
                rec = shared.recorder(f"/{t.controller}") if shared is not None and t.seed == seed0 else None
                rows.append(bench.run_task(t, rec))
                advance(rows[-1])
    except KeyboardInterrupt:
        err.print(f"interrupted after {len(rows)} of {len(tasks)} episodes"
                  + (f"; the recording {rec_path} keeps the runs so far" if shared is not None else ""))
        raise typer.Exit(130) from None
    finally:
        if shared is not None:
            shared.close()
    summaries = summarize(rows)
    if json_out:
        doc = {"world": w.name, "optimal_length_m": tasks[0].optimal_length_m,
               "seeds": list(range(seed0, seed0 + seeds)), "summary": [s.as_dict() for s in summaries],
               "rows": [bench.jsonable_row(r) for r in rows]}
        sys.stdout.write(json.dumps(doc, allow_nan=False) + "\n")
        return
    _print_table(_compare_table(w, tasks[0].optimal_length_m, seed0, seeds, summaries))
    _report_errors(rows)
    if shared is not None:
        out.print(f"recording: {rec_path}  (open it with: ebapf view {rec_path})")


def _open_shared_recording(record: Path, world: WorldSpec, seed0: int) -> tuple[Any, Path]:
    """Check ``--record`` and open the shared recording; ``(recording, path)``."""
    from ebapf_sim import recording

    path = (recording.default_record_path(world.name, "compare", seed0) if str(record) == "auto" else record)
    try:
        path = recording.check_record_path(path)
    except recording.RecordingPathError as exc:
        raise BadInput(f"--record: {exc}") from None
    return recording.SharedRecording(path, f"compare-{world.name}-seed{seed0}"), path


def _compare_table(world: WorldSpec, optimal: float | None, seed0: int, seeds: int,
                   summaries: Sequence[GroupSummary]) -> Table:
    opt = f"optimal {optimal:.2f} m" if optimal else "no collision-free path"
    table = Table(box=box.SIMPLE_HEAD, title=f"{world.name} · seeds {seed0}..{seed0 + seeds - 1} · {opt}",
                  caption="path, × optimal and steps: medians over the episodes that reached the goal; "
                          "contacts, equilibria, sources: means per episode")
    for col in ("controller", "success", "path (m)", "× optimal", "steps", "contacts", "equilibria", "sources"):
        table.add_column(col, justify="left" if col == "controller" else "right")
    for s in summaries:
        label = s.controller if s.params == "{}" else f"{s.controller} {s.params}"
        table.add_row(label, _success(s), _num(s.median_path_m), _num(s.median_ratio), _num(s.median_steps, ".0f"),
                      _num(s.mean_contacts), _num(s.mean_equilibria), _num(s.mean_sources))
    return table


def _success(s: GroupSummary) -> str:
    if not s.episodes:
        return f"— ({s.errors} errors)"
    text = f"{s.successes}/{s.episodes} ({100 * (s.success_rate or 0):.0f} %)"
    return text + (f" +{s.errors} err" if s.errors else "")


# --- bench -------------------------------------------------------------------------------------------


@app.command("bench")
def bench_cmd(
    worlds: Annotated[list[str] | None, typer.Argument(help="World files or names (default: --suite all).")] = None,
    suite: Annotated[str | None, typer.Option(help="paper (worlds/paper_*.toml) | traps (every other world file "
                                              "except gen_*) | all (both); added to WORLDS.")] = None,
    controllers: ControllersOpt = DEFAULT_CONTROLLERS,
    seeds: SeedsOpt = 10,
    seed0: Seed0Opt = 0,
    set_: SetOpt = None,
    grid: Annotated[list[str] | None, typer.Option("--grid", help="Sweep a parameter: KEY=V1,V2,... (repeatable; "
                                                   "the product of all grids is run).")] = None,
    workers: Annotated[int | None, typer.Option(min=1, help="Episodes in parallel (default: every CPU; 1 runs "
                                                "them in this process).")] = None,
    backend: Annotated[str, typer.Option(help="local (worker processes) | ray (Ray tasks; needs the ray extra).")
                       ] = "local",
    address: Annotated[str | None, typer.Option(help="Ray cluster address (--backend ray; default: start a "
                                                "local Ray instance).")] = None,
    out_path: Annotated[Path, typer.Option("--out", help="Result CSV, streamed as episodes finish; a JSON Lines "
                                           "copy (.jsonl) is written beside it.")] = Path("results.csv"),
    resume: Annotated[bool, typer.Option(help="Keep the finished rows of --out and run only the missing "
                                         "episodes (error rows are run again).")] = False,
    force: Annotated[bool, typer.Option(help="Overwrite an existing --out.")] = False,
    plot: Annotated[Path | None, typer.Option(help="Draw success rate and path ratio per world and controller "
                                              "to this PNG (needs the plot extra).")] = None,
) -> None:
    """Run every (world, controller, seed, parameter set) once; stream rows to a CSV; summarise."""
    try:
        tasks = _plan_bench(worlds, suite, controllers, seeds, seed0, set_, grid)
        nworkers = workers or os.cpu_count() or 1
        _check_bench_options(backend, address, plot, out_path, resume=resume, force=force)
    except (BadInput, ParamError, bench.BenchError) as exc:
        raise fail(str(exc)) from None

    kept = bench.finished_rows(out_path) if resume else None
    plan_keys = {t.key: i for i, t in enumerate(tasks)}
    previous = [r for r in kept or [] if bench.row_key(r) in plan_keys]
    done = {bench.row_key(r) for r in previous}
    todo = [t for t in tasks if t.key not in done]
    if resume:
        err.print(f"resume: {len(done)} of {len(tasks)} episodes already in {out_path}; running {len(todo)}")
    new_rows = _run_bench(todo, out_path, nworkers, backend, address, kept=kept)
    rows = sorted(previous + new_rows, key=lambda r: plan_keys[bench.row_key(r)])
    summaries = summarize(rows)
    _print_table(_bench_table(summaries))
    _report_errors(new_rows)
    out.print(f"results: {out_path} and {bench.jsonl_path(out_path)} ({len(rows)} rows)")
    if plot is not None:
        bench.plot_summary(summaries, plot)
        out.print(f"plot: {plot}")


def _plan_bench(worlds: list[str] | None, suite: str | None, controllers: str, seeds: int, seed0: int,
                set_: list[str] | None, grid: list[str] | None) -> list[bench.Task]:
    names = parse_controllers(controllers)
    sets = bench.param_sets(parse_sets(set_), parse_grid(grid))
    specs: list[str] = list(worlds or [])
    if suite is not None or not specs:
        specs += [str(p) for p in bench.suite_files(suite or "all", worlds_dir())]
    return bench.plan_tasks([open_world(s) for s in specs], names, range(seed0, seed0 + seeds), sets)


def _check_bench_options(backend: str, address: str | None, plot: Path | None, out_path: Path, *,
                         resume: bool, force: bool) -> None:
    if backend not in bench.BACKENDS:
        raise BadInput(f"--backend {backend!r}: choose from {', '.join(bench.BACKENDS)}")
    if address is not None and backend != "ray":
        raise BadInput("--address: only with --backend ray")
    if backend == "ray" and not bench.ray_available():
        raise BadInput("--backend ray needs Ray: pip install 'ebapf_sim[ray]'")
    if plot is not None:
        if not bench.plot_available():
            raise BadInput("--plot needs matplotlib: pip install 'ebapf_sim[plot]'")
        parent = plot.parent if str(plot.parent) else Path(".")
        if plot.is_dir() or not parent.is_dir() or not os.access(parent, os.W_OK):
            raise BadInput(f"--plot: cannot write {plot}")
    if resume and force:
        raise BadInput("--resume and --force: choose one")
    bench.check_out_path(out_path, resume=resume, force=force)


def _run_bench(tasks: list[bench.Task], out_path: Path, workers: int, backend: str, address: str | None, *,
               kept: list[dict[str, Any]] | None) -> list[dict[str, Any]]:
    """Run the sweep, streaming rows to the files; on an interrupt keep them and exit 130.

    The files are touched only once the backend is up: with ``kept`` (resume) they are rewritten
    to hold those rows and then appended to, else created (or truncated, with ``--force``).
    """
    rows: list[dict[str, Any]] = []
    t0 = time.perf_counter()
    try:
        with contextlib.ExitStack() as stack:
            stack.enter_context(sigterm_as_interrupt())
            try:
                results = stack.enter_context(bench.open_sweep(tasks, workers=workers, backend=backend,
                                                               address=address))
            except bench.BenchError as exc:
                raise fail(str(exc)) from None
            if kept is not None:
                bench.rewrite_results(out_path, kept)
            writer = stack.enter_context(bench.ResultWriter(out_path, append=kept is not None))
            advance = stack.enter_context(_progress(len(tasks), "episodes"))
            for row in results:
                writer.write(row)
                rows.append(row)
                advance(row)
    except KeyboardInterrupt:
        err.print(f"interrupted: {len(rows)} of {len(tasks)} episodes done; their rows are kept in {out_path} "
                  "(finish the sweep with --resume)", soft_wrap=True)
        raise typer.Exit(130) from None
    where = f"ray at {address}" if address else f"{backend}, {workers} worker{'s' if workers != 1 else ''}"
    out.print(f"sweep: {len(tasks)} episodes in {time.perf_counter() - t0:.2f} s ({where})")
    return rows


def _bench_table(summaries: Sequence[GroupSummary]) -> Table:
    grid = any(s.params != "{}" for s in summaries)
    errors = any(s.errors for s in summaries)
    caption = ("× optimal and steps: medians over successful episodes; contacts: share of episodes with ≥ 1 "
               "contact · mean contacts; wall: median")
    table = Table(title="benchmark", box=box.SIMPLE_HEAD, caption=caption)
    cols = ["world", "controller", *(["params"] if grid else []), "n", "success (95 % CI)", "× optimal", "steps",
            "contacts", "wall s", *(["errors"] if errors else [])]
    for col in cols:
        table.add_column(col, justify="left" if col in ("world", "controller", "params") else "right")
    for s in summaries:
        cells = [s.world, s.controller, *([s.params] if grid else []), str(s.episodes), _rate_ci(s),
                 _num(s.median_ratio), _num(s.median_steps, ".0f"),
                 _contacts(s),
                 _num(s.median_wall_s), *([str(s.errors)] if errors else [])]
        table.add_row(*cells)
    return table


def _rate_ci(s: GroupSummary) -> str:
    if s.success_rate is None:
        return "—"
    return f"{100 * s.success_rate:.0f} % ({100 * s.ci_low:.0f}–{100 * s.ci_high:.0f})"


def _contacts(s: GroupSummary) -> str:
    if s.contact_share is None:
        return "—"
    return f"{100 * s.contact_share:.0f} % · {_num(s.mean_contacts, '.1f')}"


# --- worlds generate ---------------------------------------------------------------------------------


@worlds_app.command("generate")
def worlds_generate(
    kind: Annotated[str, typer.Option(help="clutter | u-trap | corridor | maze.")],
    out_file: Annotated[Path, typer.Option("--out", help="World file to write (.toml).")],
    seed: Annotated[int, typer.Option(min=0, help="Generator seed: the same kind, seed and size give the same "
                                      "world.")] = 0,
    size: Annotated[float, typer.Option(help="Side of the square world (m).")] = 20.0,
    force: Annotated[bool, typer.Option(help="Overwrite an existing file.")] = False,
) -> None:
    """Generate a procedural world and write it as a world file."""
    from ebapf_sim.worldgen import KINDS, generate_world

    try:
        if kind not in KINDS:
            raise BadInput(f"--kind {kind!r}: choose from {', '.join(KINDS)}")
        parent = out_file.parent if str(out_file.parent) else Path(".")
        if out_file.is_dir() or not parent.is_dir():
            raise BadInput(f"--out: cannot write {out_file}")
        if out_file.exists() and not force:
            raise BadInput(f"--out: {out_file} exists (overwrite it with --force)")
        world = generate_world(kind, seed, size_m=size)
    except (BadInput, ValueError, RuntimeError) as exc:
        raise fail(str(exc)) from None
    try:
        bench.write_atomic(out_file, world.to_toml())
    except OSError as exc:
        raise fail(f"--out: {out_file}: {exc.strerror or exc}") from None
    out.print(f"wrote {out_file} ({world.name}, {len(world.obstacles)} obstacles)")
