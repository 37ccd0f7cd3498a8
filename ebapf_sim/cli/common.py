"""What every ``ebapf`` command shares: the consoles, one-line errors, ``--set`` parsing, opening a world,
the progress bar and table printing."""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable, Iterator, Sequence
from typing import Annotated, Any

import typer
from rich.console import Console
from rich.table import Table

from ebapf_sim.catalog import find_world
from ebapf_sim.controllers import controller_class
from ebapf_sim.fileio import WRITE_FAILURE_EXIT
from ebapf_sim.limits import OPTIMAL_NOTE_VERTICES
from ebapf_sim.world import MAP_SUFFIXES, WorldError, WorldSpec, is_map_file
from ebapf_sim.world import open_world as open_world_file

out = Console(highlight=False, soft_wrap=True)  # a line printed is a line (a pipe is not wrapped at 80 columns)
err = Console(stderr=True, highlight=False)

DEFAULT_CONTROLLERS = "apf,ebapf"

ControllersOpt = Annotated[str, typer.Option("--controllers", "-c", help="Comma-separated controller names "
                                             "(see `ebapf controllers`).")]
SeedsOpt = Annotated[int, typer.Option("--seeds", min=1, help="Episodes per controller (and world, parameter "
                                       "set): seeds SEED0 .. SEED0+N-1.")]
Seed0Opt = Annotated[int, typer.Option("--seed0", min=0, help="First seed.")]
SetOpt = Annotated[list[str] | None, typer.Option("--set", help="Parameter override KEY=VALUE (repeatable); a key "
                                                  "applies to every selected controller that has it.")]


class BadInput(Exception):
    """Bad user input: reported as one line, exit status 2."""


_interrupt_said = False


def interrupted(message: str = "interrupted") -> typer.Exit:
    """Say on stderr, in one line, what an interrupted command keeps, and return the exit to raise (status 130)."""
    global _interrupt_said
    err.print(message, soft_wrap=True)
    _interrupt_said = True
    return typer.Exit(130)


def interrupt_said(*, clear: bool = False) -> bool:
    """Whether the command has said how it was interrupted (typer turns any other Ctrl-C into a silent 130);
    ``clear``: and forget it (a new command starts)."""
    global _interrupt_said
    said = _interrupt_said
    if clear:
        _interrupt_said = False
    return said


def fail(message: str) -> typer.Exit:
    """Print ``error: MESSAGE`` (one line) to stderr; the exit (status 2) to raise."""
    err.print(f"error: {message}", markup=False, soft_wrap=True)
    return typer.Exit(2)


def write_failed(exc: OSError) -> typer.Exit:
    """Print ``error: PATH: what (OS error)`` (one line) for an output that could not be written; the exit
    (status :data:`~ebapf_sim.fileio.WRITE_FAILURE_EXIT`, 1) to raise."""
    text = str(exc) if exc.filename is None or str(exc.filename) in str(exc) else \
        f"{exc.filename}: {exc.strerror or exc}"
    err.print(f"error: {' '.join(text.split())}", markup=False, soft_wrap=True)
    return typer.Exit(WRITE_FAILURE_EXIT)


def note_optimal(world: WorldSpec) -> None:
    """Say on stderr, before it starts, that the optimal-path reference of a big world may take a while."""
    vertices = sum(len(ring) for o in world.obstacles for ring in o.rings)
    if vertices > OPTIMAL_NOTE_VERTICES:
        err.print(f"note: {world.name} has {vertices:,} obstacle vertices: the optimal-path reference may take "
                  "minutes (Ctrl-C stops it)", markup=False, soft_wrap=True)


_MAPS = "Grid maps (.map, .yaml)"
StartOpt = Annotated[str | None, typer.Option("--start", metavar="X,Y", rich_help_panel=_MAPS,
                                              help="Start (m, in the map's frame).")]
GoalOpt = Annotated[str | None, typer.Option("--goal", metavar="X,Y", rich_help_panel=_MAPS,
                                             help="Goal (m, in the map's frame).")]
ScenOpt = Annotated[str | None, typer.Option("--scen", rich_help_panel=_MAPS, help="A MovingAI .scen file: start "
                                             "and goal are the cell centres of its scenario --index.")]
IndexOpt = Annotated[int | None, typer.Option("--index", min=0, rich_help_panel=_MAPS,
                                              help="The --scen scenario (0-based).")]
CellOpt = Annotated[float | None, typer.Option("--cell-m", rich_help_panel=_MAPS,
                                               help="Metres per MovingAI cell (default 1).")]
RadiusOpt = Annotated[float | None, typer.Option("--radius-m", rich_help_panel=_MAPS, help="Robot radius (m; "
                                                 "default a quarter cell on a MovingAI map, 0.105 m on a ROS map).")]
RaysOpt = Annotated[int | None, typer.Option("--rays", rich_help_panel=_MAPS, help="Sensor rays (default 36).")]
RangeOpt = Annotated[float | None, typer.Option("--range-m", rich_help_panel=_MAPS,
                                                help="Sensor range (m, default 3).")]


def parse_xy(text: str, flag: str) -> tuple[float, float]:
    """``"1.5,-2"`` -> ``(1.5, -2.0)``; anything else is bad input naming ``flag``."""
    parts = text.split(",")
    try:
        x, y = (float(p) for p in parts)
    except ValueError:
        raise BadInput(f"{flag}: expected X,Y in metres, got {text!r}") from None
    return x, y


def map_options(*, start: str | None = None, goal: str | None = None, scen: str | None = None,
                index: int | None = None, cell_m: float | None = None, radius_m: float | None = None,
                rays: int | None = None, range_m: float | None = None) -> dict[str, Any]:
    """The grid-map flags that were given, as keyword arguments of :func:`ebapf_sim.world.open_world`."""
    opts = {"start": None if start is None else parse_xy(start, "--start"),
            "goal": None if goal is None else parse_xy(goal, "--goal"), "scen": scen, "index": index,
            "cell_m": cell_m, "radius_m": radius_m, "rays": rays, "range_m": range_m}
    return {k: v for k, v in opts.items() if v is not None}


def open_world(spec: str, **map_opts: Any) -> WorldSpec:
    """A world given as a path or a name (:func:`ebapf_sim.catalog.find_world`): a world file, or a grid map
    imported with ``map_opts`` (:func:`ebapf_sim.world.open_world`); a bad one is :class:`BadInput`."""
    try:
        path = find_world(spec)
        given = [k for k, v in map_opts.items() if v is not None]
        if given and not is_map_file(path):  # named as the flag the user typed
            raise BadInput(f"--{given[0].replace('_', '-')}: only for grid maps ({', '.join(MAP_SUFFIXES)}); "
                           f"{path} is a world file")
        return open_world_file(path, **map_opts)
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


def parse_controllers(spec: str) -> list[str]:
    """``"apf, ebapf"`` -> ``["apf", "ebapf"]`` (validated, duplicates dropped)."""
    names = list(dict.fromkeys(n.strip() for n in spec.split(",") if n.strip()))
    if not names:
        raise BadInput("--controllers: give at least one controller name")
    for n in names:
        controller_class(n)
    return names


def fmt(v: Any) -> str:
    """A parameter value for a table: floats to 3 decimals, ``inf`` as such."""
    if isinstance(v, float):
        return "inf" if math.isinf(v) else f"{v:.3f}"
    return str(v)


def num(v: float | None, spec: str = ".2f", none: str = "—") -> str:
    """An optional number for a table (``—`` when there is none)."""
    return none if v is None else format(v, spec)


@contextlib.contextmanager
def progress(label: str, *, total: int | None = None, enabled: bool = True
             ) -> Iterator[Callable[[int, int], None] | None]:
    """A progress bar on a terminal's stderr.

    Yields ``show(completed, errors)`` that moves the bar, or ``None`` when stderr is not a
    terminal (or not ``enabled``), so that callers pass no callback at all.
    """
    if not (enabled and err.is_terminal):
        yield None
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

        def show(completed: int, errors: int = 0) -> None:
            prog.update(task, completed=completed, errors=f"{errors} errors" if errors else "")

        yield show


class RowCounter:
    """An ``on_row`` callback: counts finished episodes (a fleet's episode by its robot 0's row) and
    error rows, and moves a :func:`progress` bar (``show``) when there is one."""

    def __init__(self, show: Callable[[int, int], None] | None = None):
        self.show = show
        self.done = self.errors = 0

    def __call__(self, row: dict[str, Any]) -> None:
        if row.get("robot"):  # a fleet's robot 1, 2, ...: the episode was counted with robot 0
            return
        self.done += 1
        self.errors += bool(row.get("error"))
        if self.show is not None:
            self.show(self.done, self.errors)


def print_table(table: Table) -> None:
    """Print a table to stdout; not cut to 80 columns when stdout is a file or a pipe."""
    if out.is_terminal:
        out.print(table)
    else:
        Console(width=200, highlight=False).print(table)


def report_errors(rows: Sequence[dict[str, Any]]) -> None:
    """Warn on stderr about rows whose episode raised (up to three distinct messages)."""
    failed = [r for r in rows if r.get("error")]
    if not failed:
        return
    err.print(f"warning: {len(failed)} episode(s) raised; their rows carry the error:", markup=False)
    for msg in list(dict.fromkeys(r["error"] for r in failed))[:3]:
        example = next(r for r in failed if r["error"] == msg)
        err.print(f"  {example['world']} · {example['controller']} · seed {example['seed']}: {msg}", markup=False,
                  soft_wrap=True)
