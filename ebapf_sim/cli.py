"""The ``ebapf`` command line: parse, validate, call the library. No simulation logic lives here."""

from __future__ import annotations

import json
import math
import sys
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console
from rich.table import Table

from ebapf_sim.controllers import ParamError, controller_names
from ebapf_sim.signals import sigterm_as_interrupt
from ebapf_sim.world import WorldError, WorldSpec, load_world

app = typer.Typer(help="Simulate APF and EB-APF navigation in polygonal worlds, record it, benchmark it.",
                  no_args_is_help=True, add_completion=False, pretty_exceptions_enable=False)
worlds_app = typer.Typer(help="List, show and validate world files.", no_args_is_help=True)
app.add_typer(worlds_app, name="worlds")

out = Console(highlight=False)
err = Console(stderr=True, highlight=False)

REPO_WORLDS = Path(__file__).resolve().parent.parent / "worlds"


class BadInput(Exception):
    """Bad user input: reported as one line, exit status 2."""


def fail(message: str) -> typer.Exit:
    err.print(f"error: {message}", markup=False, soft_wrap=True)
    return typer.Exit(2)


def resolve_world_path(spec: str) -> Path:
    """A world given as a path, or as a bare name found in ./worlds or the repository's worlds/."""
    p = Path(spec)
    if p.exists() or p.suffix == ".toml" or "/" in spec:
        return p
    for d in (Path.cwd() / "worlds", REPO_WORLDS):
        cand = d / f"{spec}.toml"
        if cand.exists():
            return cand
    return p


def open_world(spec: str) -> WorldSpec:
    try:
        return load_world(resolve_world_path(spec))
    except WorldError as exc:
        raise BadInput(str(exc)) from None


def parse_sets(items: list[str] | None) -> dict[str, str]:
    """``["kr=2", "sigma_deg=30"]`` -> dict; a malformed item is bad input."""
    result: dict[str, str] = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep or not key.strip() or not value.strip():
            raise BadInput(f"--set {item!r}: expected KEY=VALUE")
        result[key.strip()] = value.strip()
    return result


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return "inf" if math.isinf(v) else f"{v:.3f}"
    return str(v)


def json_safe(d: dict[str, Any]) -> dict[str, Any]:
    return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in d.items()}


@app.command()
def run(
    world: Annotated[str, typer.Argument(help="World file (worlds/NAME.toml) or a world name.")],
    controller: Annotated[str, typer.Option("--controller", "-c", help="Controller name: "
                                            "apf | ebapf | ... (see `ebapf controllers`).")] = "ebapf",
    seed: Annotated[int, typer.Option(help="Episode seed (drives sensor noise and the sources).")] = 0,
    max_steps: Annotated[int | None, typer.Option(help="Control steps before giving up (default 4000).",
                                                  min=1)] = None,
    set_: Annotated[list[str] | None, typer.Option("--set", help="Parameter override KEY=VALUE "
                                                   "(repeatable); see the README for every key.")] = None,
    record: Annotated[Path | None, typer.Option(help="Write a Rerun recording of every step to this "
                                                ".rrd file ('auto': WORLD_CONTROLLER_seedN.rrd).")] = None,
    json_out: Annotated[bool, typer.Option("--json", help="Print exactly one JSON object (the result).")] = False,
) -> None:
    """Run one episode and print its result."""
    from ebapf_sim.episode import run_episode, split_params

    try:
        w = open_world(world)
        overrides = parse_sets(set_)
        if max_steps is not None:
            overrides["max_steps"] = str(max_steps)
        split_params(controller, overrides, w)  # validate everything before any file is touched
        recorder = None
        if record is not None:
            from ebapf_sim.recording import (
                RecordingPathError,
                RerunRecorder,
                check_record_path,
                default_record_path,
            )

            path = default_record_path(w.name, controller, seed) if str(record) == "auto" else record
            try:
                path = check_record_path(path)
            except RecordingPathError as exc:
                raise BadInput(f"--record: {exc}") from None
            recorder = RerunRecorder(path)
    except (BadInput, ParamError) as exc:
        raise fail(str(exc)) from None

    with sigterm_as_interrupt(), _progress(enabled=not json_out, total=None) as tick:
        try:
            res = run_episode(w, controller, seed=seed, params=overrides, recorder=recorder, on_step=tick)
        except KeyboardInterrupt:
            err.print("interrupted: " + (f"the recording {path} keeps the steps so far" if record else "stopped"))
            raise typer.Exit(130) from None
        except ValueError as exc:  # parameter combinations a controller rejects at reset
            raise fail(str(exc)) from None
    d = res.as_dict()
    if json_out:
        sys.stdout.write(json.dumps(json_safe(d)) + "\n")
        return
    print_summary(d, recorded=path if record is not None else None)


def print_summary(d: dict[str, Any], recorded: Path | None = None) -> None:
    outcome = {"reached_goal": "[green]reached the goal[/]", "stalled": "[red]stalled at an equilibrium[/]",
               "timeout": "[yellow]timed out[/]"}.get(d["outcome"], d["outcome"])
    out.print(f"[bold]{d['world']}[/] · {d['controller']} · seed {d['seed']}: {outcome}")
    opt = d.get("optimal_length_m")
    ratio = f" ({d['path_length_m'] / opt:.2f}× optimal {opt:.2f} m)" if opt else ""
    out.print(f"  steps {d['steps']} ({d['sim_time_s']:.1f} s simulated) · path {d['path_length_m']:.2f} m{ratio}")
    out.print(f"  contacts {d['collisions']} · min clearance {d['min_clearance_m']:.3f} m · "
              f"equilibria {d['equilibria']} · sources {d['sources_injected']} · wall {d['wall_time_s']:.2f} s")
    if recorded is not None:
        out.print(f"  recording: {recorded}  (open it with: ebapf view {recorded})")


@contextmanager
def _progress(*, enabled: bool, total: int | None):
    """A progress bar on a terminal's stderr; a no-op callback otherwise."""
    if not (enabled and err.is_terminal):
        yield None
        return
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    with Progress(TextColumn("steps {task.completed}"), BarColumn(), TimeElapsedColumn(), console=err,
                  transient=True) as prog:
        task = prog.add_task("episode", total=total)

        def tick(step: int) -> None:
            if step % 50 == 0:
                prog.update(task, completed=step)

        yield tick


@app.command("controllers")
def controllers_cmd() -> None:
    """List the registered controllers and their parameters with defaults."""
    import dataclasses

    from ebapf_sim.controllers import controller_class
    from ebapf_sim.episode import SimParams

    table = Table("controller", "parameter", "default", title="controllers (set with --set KEY=VALUE)")
    for f in dataclasses.fields(SimParams):
        table.add_row("(all)", f.name, _fmt(f.default))
    for name in controller_names():
        p = controller_class(name).Params()
        for f in dataclasses.fields(p):
            table.add_row(name, f.name, _fmt(getattr(p, f.name)))
    out.print(table)


def _world_files(directory: Path | None) -> list[Path]:
    d = directory or (Path.cwd() / "worlds" if (Path.cwd() / "worlds").is_dir() else REPO_WORLDS)
    if not d.is_dir():
        raise BadInput(f"{d}: not a directory")
    return sorted(d.glob("*.toml"))


@worlds_app.command("list")
def worlds_list(directory: Annotated[Path | None, typer.Option("--dir", help="Directory of world files "
                                                               "(default: ./worlds).")] = None) -> None:
    """List the worlds in a directory."""
    try:
        files = _world_files(directory)
    except BadInput as exc:
        raise fail(str(exc)) from None
    table = Table()
    for col in ("file", "name", "size (m)", "obstacles"):
        table.add_column(col, no_wrap=True)
    for f in files:
        try:
            w = load_world(f)
        except WorldError as exc:
            table.add_row(f.name, "[red]invalid[/]", "", "")
            err.print(f"error: {exc}", markup=False, soft_wrap=True)
            continue
        table.add_row(f.name, w.name, f"{w.width:g} × {w.height:g}", str(len(w.obstacles)))
    out.print(table)


@worlds_app.command("show")
def worlds_show(world: Annotated[str, typer.Argument(help="World file or name.")]) -> None:
    """Show a world's contents (as the TOML it normalises to)."""
    try:
        w = open_world(world)
    except BadInput as exc:
        raise fail(str(exc)) from None
    sys.stdout.write(w.to_toml())


@worlds_app.command("validate")
def worlds_validate(files: Annotated[list[str], typer.Argument(help="World files to check.")]) -> None:
    """Check world files; exit 2 if any is invalid (one line per bad file)."""
    bad = 0
    for f in files:
        try:
            w = open_world(f)
        except BadInput as exc:
            err.print(f"error: {exc}", markup=False, soft_wrap=True)
            bad += 1
            continue
        out.print(f"ok: {f} ({w.name}, {len(w.obstacles)} obstacles)")
    if bad:
        raise typer.Exit(2)


@app.command()
def view(rrd: Annotated[Path, typer.Argument(help="A .rrd recording.")],
         web: Annotated[bool, typer.Option(help="Serve the web viewer on 127.0.0.1 instead.")] = False) -> None:
    """Open a recording in the Rerun viewer (or serve it to a browser)."""
    import os
    import shutil
    import subprocess

    if not rrd.is_file():
        raise fail(f"{rrd}: no such recording")
    exe = shutil.which("rerun")
    if exe is None:
        raise fail("the `rerun` viewer is not on PATH (pip install rerun-sdk)")
    headless = not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    if web or headless:
        if headless and not web:
            err.print("no display: serving the web viewer on 127.0.0.1 instead "
                      "(or copy the file to a machine with a display and run `rerun FILE.rrd`)")
        cmd = [exe, "--serve-web", "--bind", "127.0.0.1", str(rrd)]
        err.print("open the URL printed below in a browser (Ctrl-C stops the server)")
    else:
        cmd = [exe, str(rrd)]
    try:
        raise typer.Exit(subprocess.call(cmd))
    except KeyboardInterrupt:
        raise typer.Exit(130) from None


from ebapf_sim import cli_bench  # noqa: E402,F401
