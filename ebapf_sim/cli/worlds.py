"""``ebapf worlds``: list, show, validate and generate world files."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.table import Table

from ebapf_sim.catalog import default_worlds_dir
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
    open_world,
    out,
    print_table,
    write_failed,
)
from ebapf_sim.controllers import ParamError
from ebapf_sim.fileio import OutputWriteError, UnwritablePathError, check_writable
from ebapf_sim.limits import LimitError
from ebapf_sim.limits import check as check_limit
from ebapf_sim.world import WorldError, load_world

app = typer.Typer(help="List, show, validate, generate and import world files.", no_args_is_help=True)


@app.command("list")
def worlds_list(directory: Annotated[Path | None, typer.Option("--dir", help="Directory of world files "
                                                               "(default: ./worlds, else $EBAPF_WORLDS, "
                                                               "else the checkout's worlds/).")] = None) -> None:
    """List the worlds in a directory; exit 1 if any file is invalid (listed as such, its error on stderr)."""
    d = directory or default_worlds_dir()
    if not d.is_dir():
        raise fail(f"{d}: not a directory")
    table = Table()
    for col in ("file", "name", "size (m)", "obstacles", "movers", "robots"):
        table.add_column(col, no_wrap=True)
    from ebapf_sim.episode import check_world_params

    invalid = 0
    for f in sorted(d.glob("*.toml")):
        try:
            w = load_world(f)
            check_world_params(w)
        except (WorldError, ParamError) as exc:
            table.add_row(f.name, "[red]invalid[/]", "", "", "", "")
            err.print(f"error: {exc}", markup=False, soft_wrap=True)
            invalid += 1
            continue
        table.add_row(f.name, w.name, f"{w.width:g} × {w.height:g}", str(len(w.obstacles)), str(len(w.movers)),
                      str(len(w.agents)))
    print_table(table)
    if invalid:
        raise typer.Exit(1)


def contents(w: Any) -> str:
    """``14 obstacles`` (plus ``, 2 movers, 4 robots`` when there are any)."""
    parts = [f"{len(w.obstacles)} obstacles"]
    if w.movers:
        parts.append(f"{len(w.movers)} mover{'s' if len(w.movers) > 1 else ''}")
    if w.multi_robot:
        parts.append(f"{len(w.agents)} robot{'s' if len(w.agents) > 1 else ''}")
    return ", ".join(parts)


@app.command("show")
def worlds_show(world: Annotated[str, typer.Argument(help="World file or name.")]) -> None:
    """Show a world's contents (as the TOML it normalises to)."""
    try:
        w = open_world(world)
    except BadInput as exc:
        raise fail(str(exc)) from None
    sys.stdout.write(w.to_toml())


@app.command("validate")
def worlds_validate(files: Annotated[list[str], typer.Argument(help="World files to check.")]) -> None:
    """Check world files; exit 2 if any is invalid (one line per bad file)."""
    from ebapf_sim.episode import check_world_params

    bad = 0
    for f in files:
        try:
            w = open_world(f)
            check_world_params(w)
        except (BadInput, ParamError) as exc:
            err.print(f"error: {exc}", markup=False, soft_wrap=True)
            bad += 1
            continue
        out.print(f"ok: {f} ({w.name}, {contents(w)})")
    if bad:
        raise typer.Exit(2)


@app.command("generate")
def worlds_generate(
    kind: Annotated[str, typer.Option(help="clutter | u-trap | corridor | maze.")],
    out_file: Annotated[Path, typer.Option("--out", help="World file to write (.toml).")],
    seed: Annotated[int, typer.Option(min=0, help="Generator seed: the same kind, seed and size give the same "
                                      "world.")] = 0,
    size: Annotated[float, typer.Option(help="Side of the square world (m; 8 to 100).")] = 20.0,
    force: Annotated[bool, typer.Option(help="Overwrite an existing file.")] = False,
) -> None:
    """Generate a procedural world and write it as a world file."""
    from ebapf_sim.bench import write_atomic
    from ebapf_sim.worldgen import KINDS, generate_world

    try:
        if kind not in KINDS:
            raise BadInput(f"--kind {kind!r}: choose from {', '.join(KINDS)}")
        try:
            check_limit("generate.size", size, name="--size")
        except LimitError as exc:
            raise BadInput(str(exc)) from None
        check_writable(out_file)
        if out_file.exists() and not force:
            raise BadInput(f"--out: {out_file} exists (overwrite it with --force)")
        world = generate_world(kind, seed, size_m=size)
    except UnwritablePathError as exc:
        raise fail(f"--out: {exc}") from None
    except (BadInput, ValueError, RuntimeError) as exc:  # a bad kind or size; no solvable world for this seed
        raise fail(str(exc)) from None
    try:
        write_atomic(out_file, world.to_toml())
    except OSError as exc:  # write_atomic leaves no partial file
        raise write_failed(OutputWriteError(out_file, exc, tail="; nothing was written")) from None
    out.print(f"wrote {out_file} ({world.name}, {len(world.obstacles)} obstacles)")


@app.command("import")
def worlds_import(
    map_file: Annotated[Path, typer.Argument(metavar="MAP", help="A MovingAI .map or a ROS map_server .yaml.")],
    out_path: Annotated[Path, typer.Option("--out", help="World file to write (FILE.toml), or a directory "
                                           "(created if missing) to write NAME.toml in; a directory for --pairs.")],
    start: StartOpt = None, goal: GoalOpt = None, scen: ScenOpt = None, index: IndexOpt = None,
    pairs: Annotated[int | None, typer.Option("--pairs", min=1, rich_help_panel="Grid maps (.map, .yaml)",
                                              help="Draw N seeded start/goal pairs, one world each "
                                              "(default without --start/--goal or --scen: one pair).")] = None,
    seed: Annotated[int, typer.Option("--seed", min=0, rich_help_panel="Grid maps (.map, .yaml)",
                                      help="Seed of the drawn pairs.")] = 0,
    cell_m: CellOpt = None, radius_m: RadiusOpt = None, rays: RaysOpt = None, range_m: RangeOpt = None,
    force: Annotated[bool, typer.Option(help="Overwrite existing files.")] = False,
) -> None:
    """Import a grid map as world files (obstacles are the map's blocked cells, exactly)."""
    from ebapf_sim.bench import write_atomic
    from ebapf_sim.world import import_map

    try:
        opts = map_options(start=start, goal=goal, scen=scen, index=index, cell_m=cell_m, radius_m=radius_m,
                           rays=rays, range_m=range_m)
        if pairs is None and not {"start", "goal", "scen"} & opts.keys():
            pairs = 1
        to_dir = out_path.suffix.lower() != ".toml"
        if to_dir:
            if out_path.exists() and not out_path.is_dir():
                raise BadInput(f"--out: {out_path} exists and is not a directory")
            if not out_path.parent.is_dir():
                raise BadInput(f"--out: directory {out_path.parent} does not exist")
            if not out_path.exists():  # the directory will be made: its parent must take it
                check_writable(out_path)
        else:
            if (pairs or 1) > 1:
                raise BadInput(f"--out: --pairs {pairs} writes {pairs} files: give a directory, not {out_path}")
            _check_target(check_writable(out_path), force)
        result = import_map(map_file, pairs=pairs, seed=seed, **opts)
        targets = [out_path / f"{w.name}.toml" for w in result.worlds] if to_dir else [out_path]
        for target in targets if to_dir and out_path.is_dir() else []:
            _check_target(check_writable(target), force)
    except UnwritablePathError as exc:
        raise fail(f"--out: {exc}") from None
    except (BadInput, WorldError) as exc:
        raise fail(str(exc)) from None
    try:
        if to_dir:
            out_path.mkdir(exist_ok=True)
        for world, target in zip(result.worlds, targets, strict=True):
            write_atomic(target, world.to_toml())
    except OSError as exc:  # write_atomic leaves no partial file; the files written before it are whole
        raise write_failed(OutputWriteError(exc.filename or out_path, exc)) from None
    filled = (f", {result.filled_area_m2:g} m² in {result.filled_regions} unreachable region(s) filled"
              if result.filled_regions else "")
    out.print(f"{result.grid.detail}: blocked {result.blocked_area_m2:g} m²{filled}", soft_wrap=True)
    for world, target in zip(result.worlds, targets, strict=True):
        out.print(f"wrote {target} ({world.name}, {len(world.obstacles)} obstacles, {world.edges().shape[0]} edges; "
                  f"start {_xy(world.robot.start)}, goal {_xy(world.goal.position)})", soft_wrap=True)


def _check_target(target: Path, force: bool) -> None:
    if target.exists() and not force:
        raise BadInput(f"--out: {target} exists (overwrite it with --force)")


def _xy(p: tuple[float, float]) -> str:
    return f"{p[0]:g},{p[1]:g}"
