"""``ebapf bench``: a sweep over worlds, controllers, seeds and parameter sets, streamed to result files."""

from __future__ import annotations

import contextlib
import os
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Annotated, Any

import typer
from rich import box
from rich.table import Table

from ebapf_sim import bench
from ebapf_sim.cli.common import (
    DEFAULT_CONTROLLERS,
    BadInput,
    ControllersOpt,
    Seed0Opt,
    SeedsOpt,
    SetOpt,
    err,
    fail,
    num,
    open_world,
    out,
    parse_controllers,
    parse_sets,
    print_table,
    progress,
    report_errors,
    row_counter,
    worlds_dir,
)
from ebapf_sim.controllers import ParamError
from ebapf_sim.signals import sigterm_as_interrupt
from ebapf_sim.stats import GroupSummary, summarize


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
    print_table(_bench_table(summaries))
    report_errors(new_rows)
    out.print(f"results: {out_path} and {bench.jsonl_path(out_path)} ({len(rows)} rows)")
    if plot is not None:
        bench.plot_summary(summaries, plot)
        out.print(f"plot: {plot}")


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
            advance = row_counter(stack.enter_context(progress("episodes", total=len(tasks))))
            for row in results:
                writer.write(row)
                rows.append(row)
                if advance is not None:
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
                 num(s.median_ratio), num(s.median_steps, ".0f"), _contacts(s),
                 num(s.median_wall_s), *([str(s.errors)] if errors else [])]
        table.add_row(*cells)
    return table


def _rate_ci(s: GroupSummary) -> str:
    if s.success_rate is None:
        return "—"
    return f"{100 * s.success_rate:.0f} % ({100 * s.ci_low:.0f}–{100 * s.ci_high:.0f})"


def _contacts(s: GroupSummary) -> str:
    if s.contact_share is None:
        return "—"
    return f"{100 * s.contact_share:.0f} % · {num(s.mean_contacts, '.1f')}"
