"""``ebapf compare``: controllers side by side on one world with the same seeds."""

from __future__ import annotations

import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Annotated, Any

import typer
from rich import box
from rich.table import Table

from ebapf_sim import bench
from ebapf_sim.bench import GroupSummary, summarize
from ebapf_sim.cli.common import (
    DEFAULT_CONTROLLERS,
    BadInput,
    CellOpt,
    ControllersOpt,
    GoalOpt,
    IndexOpt,
    RadiusOpt,
    RangeOpt,
    RaysOpt,
    RowCounter,
    ScenOpt,
    Seed0Opt,
    SeedsOpt,
    SetOpt,
    StartOpt,
    fail,
    interrupted,
    map_options,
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


def compare(
    world: Annotated[str, typer.Argument(help="World file (worlds/NAME.toml), a world name, or a grid map "
                                        "(MovingAI .map, ROS .yaml; see the map options).")],
    controllers: ControllersOpt = DEFAULT_CONTROLLERS,
    seeds: SeedsOpt = 10,
    seed0: Seed0Opt = 0,
    set_: SetOpt = None,
    record: Annotated[Path | None, typer.Option(help="Write one Rerun recording of each controller's first-seed "
                                                "run, each under its own entity root (/apf/..., /ebapf/...) "
                                                "('auto': WORLD_compare_seedN.rrd).")] = None,
    json_out: Annotated[bool, typer.Option("--json", help="Print exactly one JSON object (summary and rows).")
                        ] = False,
    start: StartOpt = None, goal: GoalOpt = None, scen: ScenOpt = None, index: IndexOpt = None,
    cell_m: CellOpt = None, radius_m: RadiusOpt = None, rays: RaysOpt = None, range_m: RangeOpt = None,
) -> None:
    """Run controllers side by side on one world with the same seeds and compare them."""
    try:
        w = open_world(world, **map_options(start=start, goal=goal, scen=scen, index=index, cell_m=cell_m,
                                            radius_m=radius_m, rays=rays, range_m=range_m))
        names = parse_controllers(controllers)
        sets = [parse_sets(set_)]
        tasks = bench.plan_tasks([w], names, range(seed0, seed0 + seeds), sets, optimal=False)  # every value checked
        rec_path = _record_path(record, w, seed0) if record is not None else None
        note_optimal(w)  # said once everything is checked: bad input is one line
        tasks = bench.with_optimal(tasks)
        shared = _open_shared_recording(rec_path, w, seed0) if rec_path is not None else None
    except (BadInput, ParamError, bench.BenchError) as exc:
        raise fail(str(exc)) from None

    first = (lambda t: shared.recorder(f"/{t.controller}") if t.seed == seed0 else None) if shared is not None else None
    counter = RowCounter()
    try:
        with sigterm_as_interrupt(), progress("episodes", total=len(tasks)) as show:
            counter.show = show
            rows = bench.run_serial(tasks, recorder_for=first, on_row=counter)
    except KeyboardInterrupt:
        kept = f"; the recording {rec_path} keeps the runs so far" if shared is not None else ""
        raise interrupted(f"interrupted after {counter.done} of {len(tasks)} episodes{kept}") from None
    finally:
        try:
            if shared is not None:
                shared.close()
        except OutputWriteError as exc:
            raise write_failed(exc) from None
    summaries = summarize(rows)
    if json_out:
        doc = {"world": w.name, "optimal_length_m": tasks[0].optimal_length_m,
               "seeds": list(range(seed0, seed0 + seeds)), "summary": [s.as_dict() for s in summaries],
               "rows": [bench.jsonable_row(r) for r in rows]}
        sys.stdout.write(json.dumps(doc, allow_nan=False) + "\n")
        return
    print_table(_compare_table(w, tasks[0].optimal_length_m, seed0, seeds, summaries))
    report_errors(rows)
    if shared is not None:
        out.print(f"recording: {rec_path}  (open it with: ebapf view {rec_path})")


def _record_path(record: Path, world: WorldSpec, seed0: int) -> Path:
    """The checked ``--record`` path ('auto': WORLD_compare_seedN.rrd)."""
    from ebapf_sim import recording

    path = (recording.default_record_path(world.name, "compare", seed0) if str(record) == "auto" else record)
    try:
        return recording.check_record_path(path)
    except recording.RecordingPathError as exc:
        raise BadInput(f"--record: {exc}") from None


def _open_shared_recording(path: Path, world: WorldSpec, seed0: int) -> Any:
    """Open the shared recording at the checked ``path``."""
    from ebapf_sim import recording

    try:
        return recording.SharedRecording(path, f"compare-{world.name}-seed{seed0}")
    except recording.RecordingPathError as exc:  # changed since it was checked
        raise BadInput(f"--record: {exc}") from None


def _compare_table(world: WorldSpec, optimal: float | None, seed0: int, seeds: int,
                   summaries: Sequence[GroupSummary]) -> Table:
    opt = f"optimal {optimal:.2f} m" if optimal else "no collision-free path"
    shared = {s.params for s in summaries}  # the same overrides for every controller: said once, in the title
    common = shared.pop() if len(shared) == 1 else "{}"
    sets = "" if common == "{}" else f" · {common}"
    table = Table(box=box.SIMPLE_HEAD, title=f"{world.name} · seeds {seed0}..{seed0 + seeds - 1} · {opt}{sets}",
                  caption="path, × optimal and steps: medians over the episodes that reached the goal; "
                          "contacts, equilibria, sources: means per episode")
    for col in ("controller", "success", "path (m)", "× optimal", "steps", "contacts", "equilibria", "sources"):
        table.add_column(col, justify="left" if col == "controller" else "right")
    for s in summaries:
        label = s.controller if s.params in ("{}", common) else f"{s.controller} {s.params}"
        table.add_row(label, _success(s), num(s.median_path_m), num(s.median_ratio), num(s.median_steps, ".0f"),
                      num(s.mean_contacts), num(s.mean_equilibria), num(s.mean_sources))
    return table


def _success(s: GroupSummary) -> str:
    if not s.episodes:
        return f"— ({s.errors} errors)"
    text = f"{s.successes}/{s.episodes} ({100 * (s.success_rate or 0):.0f} %)"
    return text + (f" +{s.errors} err" if s.errors else "")
