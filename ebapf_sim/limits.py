"""The documented limits of every number the simulator accepts: one table, one checking helper.

Every numeric world-file key (``robot.mass``, ``sensor.rays``, ...), every parameter (``--set``,
``[controller]``, ``Episode(params=...)``) and the sizes that bound time and memory (grid cells,
recorded ray-steps, vertices, file size) has a range here. The world loader, the parameter parser
and ``ebapf worlds validate`` check them before anything runs; the README's "Limits" table is
printed from :data:`LIMITS` by ``python tools/param_table.py --limits`` (``tests/test_docs.py``
checks it is there). The ranges are chosen so that the force and speed arithmetic stays finite for
any accepted combination: the largest product, ``mass * kv * (v - v_desired)``, is below 1e16 N;
the obstacle repulsion's largest gradient ``kr * (1/rho_min) / rho_min**2`` below 1e19 N.

A new key joins by adding one :class:`Limit` under its name (a world key by its dotted path, a
parameter by its canonical name) and calling :func:`check` where it is parsed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["LIMITS", "Limit", "LimitError", "check", "describe", "limit_of", "limits_markdown"]


class LimitError(ValueError):
    """A number outside its documented range; ``str()`` is ``KEY: must be in [lo, hi] (got X)``."""


@dataclass(frozen=True, slots=True)
class Limit:
    """The accepted range of one number.

    Attributes:
        lo: smallest accepted value.
        hi: largest accepted value.
        unit: the unit, for the documentation.
        lo_open: ``lo`` itself is not accepted (``> lo``).
        zero: 0 is also accepted (the "automatic" value of ``cell_m``, ``max_steps``).
        integer: the value must be an integer.
        why: what the bound protects (one short phrase, for the documentation).
    """

    lo: float
    hi: float
    unit: str = ""
    lo_open: bool = False
    zero: bool = False
    integer: bool = False
    why: str = ""

    def accepts(self, value: float) -> bool:
        if isinstance(value, bool) or not isinstance(value, int | float):
            return False
        try:
            finite = math.isfinite(value)
        except OverflowError:  # an int too large for a float
            return False
        if not finite:
            return False
        if self.integer and not float(value).is_integer():
            return False
        if self.zero and value == 0:
            return True
        above = value > self.lo if self.lo_open else value >= self.lo
        return above and value <= self.hi

    def rule(self) -> str:
        """The range as text: ``in (0, 1,000,000]``, ``0 or an integer in [1, 10,000,000]``."""
        text = f"in {'(' if self.lo_open else '['}{_g(self.lo)}, {_g(self.hi)}]"
        if self.integer:
            text = f"an integer {text}"
        return f"0 or {text}" if self.zero else text


def _g(x: float) -> str:
    return f"{int(x):,}" if float(x).is_integer() and abs(x) <= 1e9 else f"{x:g}"


_FORCE = "finite force arithmetic"
LIMITS: dict[str, Limit] = {
    # -- world files -----------------------------------------------------------------------------
    "file.bytes": Limit(1, 32 * 2**20, "bytes", integer=True, why="a world file is read whole"),
    "file.depth": Limit(1, 16, "levels", integer=True, why="TOML nesting (a world needs 6)"),
    "bounds": Limit(-1e6, 1e6, "m", why="coordinates (float precision of the physics)"),
    "bounds.size": Limit(0.01, 10_000, "m", why="width and height of the world"),
    "obstacles": Limit(0, 10_000, "obstacles", integer=True, why="validation and the optimal-path reference"),
    "obstacles.vertices": Limit(0, 200_000, "vertices", integer=True,
                                why="all rings of all obstacles and movers, and the movers' paths, together"),
    "movers": Limit(0, 1_000, "movers", integer=True, why="each is a body and a moving shape in every scan"),
    "robots": Limit(0, 100, "robots", integer=True, why="each runs its own controller, sensor and map"),
    "movers.speed": Limit(0, 1_000, "m/s", lo_open=True, why="physics (a mover is a kinematic body)"),
    "movers.start_offset_m": Limit(0, 1e6, "m"),
    "robot.radius": Limit(0.001, 100, "m", why="physics and grid sizes"),
    "robot.mass": Limit(0.001, 1e6, "kg", why=_FORCE),
    "robot.max_speed": Limit(0.001, 1_000, "m/s", why=_FORCE),
    "robot.max_force": Limit(0.001, 1e9, "N", why=_FORCE),
    "robot.heading_deg": Limit(-1e6, 1e6, "deg"),
    "sensor.rays": Limit(1, 2048, "rays", integer=True, why="time and memory per step"),
    "sensor.range": Limit(0, 10_000, "m", lo_open=True),
    "sensor.fov_deg": Limit(0, 360, "deg", lo_open=True),
    "sensor.noise_std": Limit(0, 1_000, "m"),
    "goal.tolerance": Limit(0, 10_000, "m", lo_open=True),
    # -- simulation parameters -------------------------------------------------------------------
    "dt_s": Limit(1e-4, 1.0, "s", why="steps per simulated second"),
    "substeps": Limit(1, 1_000, "steps", integer=True, why="time per control step"),
    "cell_m": Limit(0.001, 100, "m", zero=True, why="0: automatic"),
    "max_steps": Limit(1, 10_000_000, "steps", zero=True, integer=True,
                       why="0: automatic; the trajectory is held in memory (16 bytes a step)"),
    # -- controller parameters -------------------------------------------------------------------
    "ka": Limit(0, 1e6, "N/m", lo_open=True, why=_FORCE),
    "q_n": Limit(0, 1e6, "N", lo_open=True, why=_FORCE),
    "d_max_m": Limit(0, 1e5, "m", lo_open=True),
    "kr": Limit(0, 1e6, "N·m", lo_open=True, why=_FORCE),
    "rho0_m": Limit(0, 10_000, "m", lo_open=True),
    "rho_min_m": Limit(1e-4, 1_000, "m", why=_FORCE),
    "v_mps": Limit(0, 1_000, "m/s", lo_open=True, why=_FORCE),
    "f_sat_n": Limit(0, 1e6, "N", lo_open=True),
    "kv": Limit(0, 1e6, "1/s", lo_open=True, why=_FORCE),
    "eq_window_s": Limit(0, 3_600, "s", lo_open=True),
    "eq_progress_m": Limit(0, 10_000, "m", lo_open=True),
    "max_equilibria": Limit(0, 1e9, "", integer=True, why="0: never give up"),
    "max_waits": Limit(0, 1e9, "", integer=True, why="waits at an equilibrium while a forgetting map changes"),
    "source_offset_m": Limit(0, 10_000, "m", lo_open=True),
    "sigma_deg": Limit(0, 360, "deg"),
    "source_kr": Limit(0, 1e6, "N·m", lo_open=True, why=_FORCE),
    "source_rho0_m": Limit(0, 10_000, "m", lo_open=True),
    "source_fmax_n": Limit(0, 1e6, "N", lo_open=True, why=_FORCE),
    "walk_s": Limit(0, 3_600, "s", lo_open=True),
    "walk_turn_s": Limit(0, 3_600, "s", lo_open=True),
    "walk_force_n": Limit(0, 1e6, "N", lo_open=True, why=_FORCE),
    "vt_offset_m": Limit(0, 10_000, "m", lo_open=True),
    "vt_timeout_s": Limit(0, 3_600, "s", lo_open=True),
    "vt_reach_m": Limit(0, 10_000, "m", lo_open=True),
    # -- derived sizes (checked once the world and the parameters are known) ---------------------
    "grid_cells": Limit(1, 2**26, "cells", integer=True,
                        why="the occupancy grid, 1 byte a cell: (width/cell_m) × (height/cell_m)"),
    "recorded_ray_steps": Limit(1, 50_000_000, "ray-steps", integer=True,
                                why="a recording: max_steps × rays (about 35 bytes each in the .rrd)"),
    # -- command-line sizes ----------------------------------------------------------------------
    "generate.size": Limit(8, 100, "m", why="`worlds generate --size` (clutter: 9 s at 100 m, 102 s at 200 m)"),
}
"""Name -> accepted range. World keys by their dotted path (``robot.mass``), parameters by their
canonical name (``kv``), derived sizes and command-line values by a descriptive name."""

OPTIMAL_NOTE_VERTICES = 2_000
"""Above this many obstacle vertices the command line says, before it starts, that the optimal-path
reference may take a while (it took 39 s for 2,000 squares, 8,000 vertices, on the 2-core VM)."""


def limit_of(key: str) -> Limit | None:
    """The limit of ``key`` (``None`` if the key has none, e.g. a string parameter)."""
    return LIMITS.get(key)


def describe(key: str) -> str:
    """``must be in [lo, hi] UNIT``: the rule of ``key`` as the error messages word it."""
    lim = LIMITS[key]
    return f"must be {lim.rule()}" + (f" {lim.unit}" if lim.unit and not lim.integer else "")


def check(key: str, value: object, *, name: str | None = None) -> None:
    """Raise :class:`LimitError` (``NAME: must be in [lo, hi] (got X)``) if ``value`` is outside ``key``'s range.

    Args:
        key: the :data:`LIMITS` entry.
        value: the number.
        name: what the message calls it (default ``key``).
    """
    lim = LIMITS[key]
    if not lim.accepts(value):  # type: ignore[arg-type]
        shown = repr(value) if not isinstance(value, int) or abs(value) < 10**12 else f"{float(value):g}"
        raise LimitError(f"{name or key}: {describe(key)} (got {shown})")


def limits_markdown() -> str:
    """The limits as the README's Markdown table (``python tools/param_table.py --limits``)."""
    rows = ["| key | accepted | unit | why |", "|---|---|---|---|"]
    for key, lim in LIMITS.items():
        rows.append(f"| `{key}` | {lim.rule()} | {lim.unit} | {lim.why} |")
    return "\n".join(rows)
