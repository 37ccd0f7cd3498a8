"""``ebapf run``: one episode, its result as a summary or one JSON object."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Annotated, Any

import typer

from ebapf_sim.bench import jsonable_row
from ebapf_sim.cli.common import (
    BadInput,
    CellOpt,
    GoalOpt,
    IndexOpt,
    RadiusOpt,
    RangeOpt,
    RaysOpt,
    ScenOpt,
    StartOpt,
    err,
    fail,
    map_options,
    note_optimal,
    open_world,
    out,
    parse_sets,
    progress,
    write_failed,
)
from ebapf_sim.controllers import ParamError
from ebapf_sim.controllers.registry import canonical_name
from ebapf_sim.fileio import OutputWriteError
from ebapf_sim.signals import sigterm_as_interrupt
from ebapf_sim.world import WorldError


def run(
    world: Annotated[str, typer.Argument(help="World file (worlds/NAME.toml), a world name, or a grid map "
                                        "(MovingAI .map, ROS .yaml; see the map options).")],
    controller: Annotated[str, typer.Option("--controller", "-c", help="Controller name: "
                                            "apf | ebapf | ... (see `ebapf controllers`).")] = "ebapf",
    seed: Annotated[int, typer.Option(min=0, help="Episode seed (drives sensor noise and the sources).")] = 0,
    max_steps: Annotated[int | None, typer.Option(help="Control steps before giving up (default: automatic, "
                                                  "at least 4000; the max_steps parameter).",
                                                  min=1)] = None,
    set_: Annotated[list[str] | None, typer.Option("--set", help="Parameter override KEY=VALUE "
                                                   "(repeatable); see the README for every key.")] = None,
    record: Annotated[Path | None, typer.Option(help="Write a Rerun recording of every step to this "
                                                ".rrd file ('auto': WORLD_CONTROLLER_seedN.rrd).")] = None,
    json_out: Annotated[bool, typer.Option("--json", help="Print exactly one JSON object (the result).")] = False,
    start: StartOpt = None, goal: GoalOpt = None, scen: ScenOpt = None, index: IndexOpt = None,
    cell_m: CellOpt = None, radius_m: RadiusOpt = None, rays: RaysOpt = None, range_m: RangeOpt = None,
) -> None:
    """Run one episode and print its result."""
    from ebapf_sim.episode import run_episode, split_params
    from ebapf_sim.optimal import optimal_length
    from ebapf_sim.params import check_recording_size

    try:
        w = open_world(world, **map_options(start=start, goal=goal, scen=scen, index=index, cell_m=cell_m,
                                            radius_m=radius_m, rays=rays, range_m=range_m))
        overrides = parse_sets(set_)
        if max_steps is not None:
            given = next((k for k in overrides if canonical_name(k) == "max_steps"), None)
            if given is not None:
                raise BadInput(f"--max-steps and --set {given}: both set max_steps; give one of them")
            overrides["max_steps"] = str(max_steps)
        sim, _ = split_params(controller, overrides, w)  # validate everything before any file is touched
        if record is not None:
            check_recording_size(sim, w)
        recorder, path = _open_recorder(record, w.name, controller, seed) if record is not None else (None, None)
    except (BadInput, ParamError) as exc:
        raise fail(str(exc)) from None

    with sigterm_as_interrupt(), progress("steps", enabled=not json_out) as show:
        tick = None if show is None else (lambda step: show(step, 0) if step % 50 == 0 else None)
        try:
            res = run_episode(w, controller, seed=seed, params=overrides, recorder=recorder, on_step=tick)
            note_optimal(w)
            res.optimal_length_m = optimal_length(w)
        except KeyboardInterrupt:
            kept = recorder is not None and recorder.begun and path is not None and path.exists()
            err.print("interrupted: " + (f"the recording {path} keeps the steps so far" if kept else "stopped"))
            raise typer.Exit(130) from None
        except OutputWriteError as exc:
            raise write_failed(exc) from None
        except (ParamError, WorldError) as exc:  # a check that needs the world and the robot together
            raise fail(str(exc)) from None
    d = res.as_dict()
    if json_out:
        sys.stdout.write(json.dumps(jsonable_row(d)) + "\n")
        return
    print_summary(d, recorded=path)


def _open_recorder(record: Path, world: str, controller: str, seed: int) -> tuple[Any, Path]:
    """Check ``--record`` and open the recording; ``(recorder, path)``."""
    from ebapf_sim import recording

    path = recording.default_record_path(world, controller, seed) if str(record) == "auto" else record
    try:
        path = recording.check_record_path(path)
    except recording.RecordingPathError as exc:
        raise BadInput(f"--record: {exc}") from None
    return recording.RerunRecorder(path), path


def print_summary(d: dict[str, Any], recorded: Path | None = None) -> None:
    """An episode result as three lines (and where its recording is)."""
    outcome = {"reached_goal": "[green]reached the goal[/]", "stalled": "[red]stalled at an equilibrium[/]",
               "timeout": "[yellow]timed out[/]"}.get(d["outcome"], d["outcome"])
    out.print(f"[bold]{d['world']}[/] · {d['controller']} · seed {d['seed']}: {outcome}")
    opt = d.get("optimal_length_m")
    ratio = ""
    if opt:  # the ratio means something only for a path that got there
        ratio = f" ({d['path_length_m'] / opt:.2f}× optimal {opt:.2f} m)" if d["reached_goal"] else \
            f" (optimal {opt:.2f} m)"
    budget = f" of {d['max_steps']}" if d.get("max_steps") else ""
    out.print(f"  steps {d['steps']}{budget} ({d['sim_time_s']:.1f} s simulated) · "
              f"path {d['path_length_m']:.2f} m{ratio}")
    out.print(f"  contacts {d['collisions']} · min clearance {d['min_clearance_m']:.3f} m · "
              f"equilibria {d['equilibria']} · sources {d['sources_injected']} · wall {d['wall_time_s']:.2f} s")
    if recorded is not None:
        out.print(f"  recording: {recorded}  (open it with: ebapf view {recorded})")
