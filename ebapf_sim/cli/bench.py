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
from ebapf_sim.bench import GroupSummary, summarize
from ebapf_sim.catalog import default_worlds_dir
from ebapf_sim.cli.common import (
    DEFAULT_CONTROLLERS,
    BadInput,
    ControllersOpt,
    RowCounter,
    Seed0Opt,
    SeedsOpt,
    SetOpt,
    err,
    fail,
    interrupted,
    note_optimal,
    num,
    open_world,
    out,
    parse_controllers,
    parse_sets,
    print_table,
    progress,
    report_errors,
    write_failed,
)
from ebapf_sim.controllers import ParamError
from ebapf_sim.fileio import OutputWriteError
from ebapf_sim.signals import sigterm_as_interrupt
from ebapf_sim.world import WorldSpec


def bench_cmd(
    worlds: Annotated[list[str] | None, typer.Argument(help="World files or names, or grid maps (.map, .yaml: "
                                                       "their seeded pair 0, see `ebapf worlds import`) "
                                                       "(default: --suite all).")] = None,
    suite: Annotated[str | None, typer.Option(help="paper (the static worlds/paper_*.toml) | traps (every other "
                                              "static world file except gen_*) | moving (the worlds with movers "
                                              "or several robots) | all (the three); added to WORLDS.")] = None,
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
                                              "to this file: PNG, or the format of its suffix (pdf, svg, ...); a name "
                                              "without one gets .png (needs the plot extra).")] = None,
) -> None:
    """Run every (world, controller, seed, parameter set) once; stream rows to a CSV; summarise."""
    try:
        opened, names, seed_range, sets = _bench_inputs(worlds, suite, controllers, seeds, seed0, set_, grid)
        tasks = bench.plan_tasks(opened, names, seed_range, sets, optimal=False)  # every value checked
        bench.check_sweep(out_path, backend=backend, address=address, resume=resume, force=force)
        plot_path = bench.check_plot_path(plot, out=out_path) if plot is not None else None
        for w in opened:  # said once everything is checked: bad input is one line
            note_optimal(w)
        tasks = bench.with_optimal(tasks)
    except (BadInput, ParamError, bench.BenchError) as exc:
        raise fail(str(exc)) from None
    nworkers = workers or os.cpu_count() or 1
    where = f"ray at {address}" if address else f"{backend}, {nworkers} worker{'s' if nworkers != 1 else ''}"

    t0 = time.perf_counter()
    shown = _SweepProgress(out_path, resume=resume)
    try:
        with shown:
            rows = bench.run_sweep(tasks, out_path, resume=resume, force=force, workers=nworkers, backend=backend,
                                   address=address, on_start=shown.start, on_row=shown, on_skipped=_say_skipped)
    except bench.BenchError as exc:
        raise fail(str(exc)) from None
    except OutputWriteError as exc:
        raise write_failed(exc) from None
    except KeyboardInterrupt:
        raise interrupted(f"interrupted: {shown.done} of {shown.total} episodes done; their rows are kept in "
                          f"{out_path} (finish the sweep with --resume)") from None
    out.print(f"sweep: {shown.total} episodes in {time.perf_counter() - t0:.2f} s ({where})")
    summaries = summarize(rows)
    print_table(_bench_table(summaries))
    report_errors(rows)
    out.print(f"results: {out_path} and {bench.jsonl_path(out_path)} ({len(rows)} rows)")
    if plot_path is not None:
        try:
            bench.plot_summary(summaries, plot_path)
        except OSError as exc:
            raise write_failed(OutputWriteError(plot_path, exc, what="cannot write the plot")) from None
        out.print(f"plot: {plot_path}")


def _say_skipped(skipped: bench.Skipped) -> None:
    err.print(f"resume: skipped {skipped}; those episodes run again", markup=False, soft_wrap=True)


class _SweepProgress(RowCounter):
    """``run_sweep``'s callbacks: the resume line, then a progress bar once the backend is up.

    While it is entered SIGTERM stops the sweep as Ctrl-C does.
    """

    def __init__(self, out_path: Path, *, resume: bool):
        super().__init__()
        self.out_path, self.resume = out_path, resume
        jl = bench.jsonl_path(out_path)
        self.source = jl if jl.exists() else out_path  # the file a resume reads (bench.read_rows)
        self.total = 0
        self._stack = contextlib.ExitStack()

    def __enter__(self) -> _SweepProgress:
        self._stack.enter_context(sigterm_as_interrupt())
        return self

    def __exit__(self, *exc: object) -> None:
        self._stack.close()

    def start(self, kept: int, todo: int) -> None:
        self.total = todo
        if self.resume:
            err.print(f"resume: {kept} of {kept + todo} episodes already done (read from {self.source}); "
                      f"running {todo}", markup=False, soft_wrap=True)
        self.show = self._stack.enter_context(progress("episodes", total=todo))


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


def _bench_inputs(worlds: list[str] | None, suite: str | None, controllers: str, seeds: int, seed0: int,
                  set_: list[str] | None, grid: list[str] | None
                  ) -> tuple[list[WorldSpec], list[str], range, list[dict[str, Any]]]:
    """The opened worlds, controller names, seeds and parameter sets of a sweep (bad input raises)."""
    names = parse_controllers(controllers)
    sets = bench.param_sets(parse_sets(set_), parse_grid(grid))
    specs: list[str] = list(worlds or [])
    if suite is not None or not specs:
        specs += [str(p) for p in bench.suite_files(suite or "all", default_worlds_dir())]
    return [open_world(s) for s in specs], names, range(seed0, seed0 + seeds), sets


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
