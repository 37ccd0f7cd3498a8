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
    fail,
    interrupted,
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
    from ebapf_sim.episode import check_params, run_episode, split_params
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
        check_params(w, controller, overrides)  # validate everything before any file is touched
        if record is not None:
            sim, _ = split_params(w.agents[0].controller or controller, overrides, w)
            check_recording_size(sim, w)
        recorder, path = _open_recorder(record, w.name, controller, seed) if record is not None else (None, None)
    except (BadInput, ParamError) as exc:
        raise fail(str(exc)) from None

    with sigterm_as_interrupt(), progress("steps", enabled=not json_out) as show:
        tick = None if show is None else (lambda step: show(step, 0) if step % 50 == 0 else None)
        try:
            note_optimal(w)  # computed after the episode
            res = run_episode(w, controller, seed=seed, params=overrides, recorder=recorder, on_step=tick,
                              compute_optimal=True)
        except KeyboardInterrupt:
            kept = recorder is not None and recorder.begun and path is not None and path.exists()
            raise interrupted("interrupted: " + (f"the recording {path} keeps the steps so far" if kept
                                                 else "stopped")) from None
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
        recorder = recording.RerunRecorder(path)  # checks the path first (recording.check_record_path)
    except recording.RecordingPathError as exc:
        raise BadInput(f"--record: {exc}") from None
    return recorder, recorder.path


_OUTCOMES = {"reached_goal": "[green]reached the goal[/]", "stalled": "[red]stalled at an equilibrium[/]",
             "timeout": "[yellow]timed out[/]"}


def print_summary(d: dict[str, Any], recorded: Path | None = None) -> None:
    """An episode result as three lines (a fleet's: one line for the scene, then each robot's), and
    where its recording is."""
    outcome = _OUTCOMES.get(d["outcome"], d["outcome"])
    out.print(f"[bold]{d['world']}[/] · {d['controller']} · seed {d['seed']}: {outcome}")
    robots = d.get("robots")
    if robots is not None:
        reached = sum(bool(r["reached_goal"]) for r in robots)
        out.print(f"  {reached} of {len(robots)} robots reached their goals · steps {d['steps']} of "
                  f"{d['max_steps']} ({d['sim_time_s']:.1f} s simulated) · {_contacts(d)} · "
                  f"wall {d['wall_time_s']:.2f} s")
        for r in robots:
            out.print(f"  robot {r['robot']} ({r['controller']}): {_OUTCOMES.get(r['outcome'], r['outcome'])} at step "
                      f"{r['steps']} · path {r['path_length_m']:.2f} m{_ratio(r)} · {_contacts(r)} · min clearance "
                      f"{r['min_clearance_m']:.3f} m · equilibria {r['equilibria']} · sources {r['sources_injected']}")
        if recorded is not None:
            out.print(f"  recording: {recorded}  (open it with: ebapf view {recorded})")
        return
    budget = f" of {d['max_steps']}" if d.get("max_steps") else ""
    out.print(f"  steps {d['steps']}{budget} ({d['sim_time_s']:.1f} s simulated) · "
              f"path {d['path_length_m']:.2f} m{_ratio(d)}")
    out.print(f"  {_contacts(d)} · min clearance {d['min_clearance_m']:.3f} m · "
              f"equilibria {d['equilibria']} · sources {d['sources_injected']} · wall {d['wall_time_s']:.2f} s")
    if recorded is not None:
        out.print(f"  recording: {recorded}  (open it with: ebapf view {recorded})")


def _contacts(d: dict[str, Any]) -> str:
    """``contacts N``, with the kinds when anything but walls was touched."""
    kinds = [(k, d.get(f"contacts_{k}") or 0) for k in ("static", "mover", "robot")]
    if all(n == 0 for k, n in kinds if k != "static"):
        return f"contacts {d['collisions']}"
    return f"contacts {d['collisions']} (" + ", ".join(f"{k} {n}" for k, n in kinds) + ")"


def _ratio(d: dict[str, Any]) -> str:
    opt = d.get("optimal_length_m")
    if not opt:
        return ""
    if d["reached_goal"]:  # the ratio means something only for a path that got there
        return f" ({d['path_length_m'] / opt:.2f}× optimal {opt:.2f} m)"
    return f" (optimal {opt:.2f} m)"

