"""Episode-level parameters, and the split of ``--set`` overrides between the simulation and a controller."""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from ebapf_sim.controllers import ParamError, controller_class, controller_names, make_params, param_names
from ebapf_sim.controllers.registry import canonical_name, canonical_params
from ebapf_sim.limits import LIMITS, check, describe
from ebapf_sim.validate import require_positive
from ebapf_sim.world import WorldSpec

MIN_BUDGET_STEPS = 4000
"""The smallest automatic step budget (the paper worlds' budget)."""

BUDGET_PERIMETERS = 2.0
"""The automatic budget lets the robot travel this many times the world's perimeter at its top speed."""

CELL_PER_RADIUS = 0.4
"""The automatic occupancy-grid cell is this fraction of the robot radius (0.1 m for the 0.25 m robot)."""


@dataclass(frozen=True, slots=True, kw_only=True)
class SimParams:
    """Episode-level parameters (settable with ``--set`` like the controller's).

    Attributes:
        dt_s: control period (s).
        substeps: fixed pymunk steps per control period.
        cell_m: occupancy-grid cell size (m); 0 means automatic: ``CELL_PER_RADIUS`` times the robot
            radius (0.1 m for the default 0.25 m robot).
        max_steps: control steps before the episode times out; 0 means automatic: enough to travel
            ``BUDGET_PERIMETERS`` times the world's perimeter at the robot's top speed, and at least
            ``MIN_BUDGET_STEPS`` (4000 on a 20 m world, 40,960 on a 256 m map).
    """

    dt_s: float = 0.05
    substeps: int = 2
    cell_m: float = 0.0
    max_steps: int = 0

    def __post_init__(self) -> None:
        require_positive(self, ("dt_s",))
        if not (self.cell_m >= 0.0 and math.isfinite(self.cell_m)):
            raise ValueError("cell_m: must be > 0 (or 0: automatic)")
        if self.substeps < 1:
            raise ValueError("substeps: must be an integer >= 1")
        if self.max_steps < 0:
            raise ValueError("max_steps: must be an integer >= 1 (or 0: automatic)")

    def resolved(self, world: WorldSpec) -> SimParams:
        """These parameters with the automatic values (0) replaced by what they are for ``world``."""
        return dataclasses.replace(self, cell_m=self.cell_m or auto_cell(world), max_steps=self.max_steps
                                   or auto_budget(world, self.dt_s))


def auto_cell(world: WorldSpec) -> float:
    """The automatic occupancy-grid cell (m) for ``world``'s robot."""
    return CELL_PER_RADIUS * world.robot.radius_m


def auto_budget(world: WorldSpec, dt_s: float) -> int:
    """The automatic step budget for ``world`` at control period ``dt_s`` (s)."""
    perimeter = 2.0 * (world.width + world.height)
    steps = math.ceil(BUDGET_PERIMETERS * perimeter / (world.robot.max_speed_mps * dt_s) - 1e-9)
    return max(MIN_BUDGET_STEPS, steps)


SIM_KEYS = param_names(SimParams)


def split_params(controller: str, overrides: Mapping[str, Any] | None,
                 world: WorldSpec | None = None) -> tuple[SimParams, Any]:
    """Validated ``(SimParams, controller params)`` from the world's ``[controller]`` table and overrides.

    Keys naming a :class:`SimParams` field go to the simulation, the rest to the controller; in
    both, an alias of :data:`~ebapf_sim.controllers.registry.PARAM_ALIASES` stands for its
    canonical name (an override replaces the world's value whichever of the two names each uses).
    Raises :class:`ParamError` with a one-line message on an unknown key, a bad value, or an alias
    given together with its canonical name.
    """
    from_world: dict[str, str] = {}  # canonical name -> the key as the world file writes it
    merged: dict[str, Any] = {}
    if world is not None:
        merged = _world_table(controller, world)
        written = {canonical_name(k): k for k, _ in world.controller}
        from_world = {k: written[k] for k in merged}
    given = canonical_params(overrides)
    for k in given:
        from_world.pop(k, None)
    merged.update(given)
    try:
        sim, ctrl = _build(controller, merged)
    except ParamError as exc:  # name the world file when the bad value is its own
        m = re.match(r"(\w+): (.*)", str(exc))
        if world is not None and m and m.group(1) in from_world:
            raise ParamError(f"{world.source}: controller.{from_world[m.group(1)]}: {m.group(2)}") from None
        raise
    if world is not None:
        check_sizes(sim, world)
    return sim, ctrl


def _build(controller: str, merged: dict[str, Any]) -> tuple[SimParams, Any]:
    """``(SimParams, controller params)`` from canonical ``merged`` values, every given number in its range."""
    sim_kw = {k: merged.pop(k) for k in list(merged) if k in SIM_KEYS}
    coerced = {}
    for k, v in sim_kw.items():
        typ = int if k in ("substeps", "max_steps") else float
        ok = isinstance(v, str) or (isinstance(v, int | float) and not isinstance(v, bool)
                                    and (typ is float or _is_integral(v)))
        try:
            if not ok:
                raise ValueError
            coerced[k] = typ(v)
        except (ValueError, OverflowError):
            raise ParamError(f"{k}: expected {typ.__name__}, got {v!r}") from None
    try:
        sim = SimParams(**coerced)
        for k, v in coerced.items():
            check(k, v)
    except ValueError as exc:
        raise ParamError(str(exc)) from None
    return sim, make_params(controller, merged)


def _is_integral(v: float) -> bool:
    try:
        return float(v).is_integer()
    except OverflowError:
        return False


def check_sizes(sim: SimParams, world: WorldSpec) -> None:
    """Raise :class:`ParamError` when ``sim`` and ``world`` together exceed what the simulator can honour.

    Checked: one substep must move the robot less than its radius; the step budget (automatic or
    given) and the occupancy grid must stay within :data:`~ebapf_sim.limits.LIMITS`.
    """
    r, vmax = world.robot.radius_m, world.robot.max_speed_mps
    h = sim.dt_s / sim.substeps
    if vmax * h >= r:
        raise ParamError(f"dt_s/substeps too large: {sim.dt_s:g} s / {sim.substeps} lets the robot of {world.source} "
                         f"(robot.max_speed = {vmax:g} m/s, robot.radius = {r:g} m) move more than its radius per "
                         f"substep; dt_s/substeps must be < {r / vmax:g} s")
    budget = sim.max_steps or auto_budget(world, sim.dt_s)
    if not LIMITS["max_steps"].accepts(budget):
        raise ParamError(f"max_steps: the automatic budget for {world.source} is {budget:,} steps (its perimeter at "
                         f"robot.max_speed = {vmax:g} m/s, dt_s = {sim.dt_s:g} s); {describe('max_steps')}: "
                         "set max_steps")
    cell = sim.cell_m or auto_cell(world)
    cells = math.ceil(world.width / cell - 1e-9) * math.ceil(world.height / cell - 1e-9)
    if not LIMITS["grid_cells"].accepts(cells):
        what = f"cell_m = {cell:g} m" if sim.cell_m else f"the automatic cell_m = {cell:g} m (robot.radius)"
        raise ParamError(f"cell_m: {what} gives {cells:,} grid cells over the bounds of {world.source}; the grid "
                         f"{describe('grid_cells')} (raise cell_m)")


def check_recording_size(sim: SimParams, world: WorldSpec) -> None:
    """Raise :class:`ParamError` when a recording of the episode could exceed the recorded ray-steps limit."""
    budget = sim.max_steps or auto_budget(world, sim.dt_s)
    ray_steps = budget * world.sensor.rays
    if not LIMITS["recorded_ray_steps"].accepts(ray_steps):
        raise ParamError(f"--record: {budget:,} steps × {world.sensor.rays} rays = {ray_steps:,} recorded ray-steps "
                         f"({world.source}); {describe('recorded_ray_steps')}: lower max_steps or sensor.rays")


def sim_params(overrides: Mapping[str, Any] | None) -> SimParams:
    """The :class:`SimParams` part of ``overrides`` alone (keys of no simulation field are ignored)."""
    sim, _ = split_params("apf", {k: v for k, v in (overrides or {}).items() if canonical_name(k) in SIM_KEYS})
    return sim


def _world_table(controller: str, world: WorldSpec) -> dict[str, Any]:
    """The world's ``[controller]`` table, canonical names, keeping the keys this controller (or the simulation) has.

    A key some other registered controller has is skipped (a world may tune EB-APF and still be run
    with classical APF); a key no controller has is an error naming the world file.
    """
    own = set(param_names(controller_class(controller).Params)) | set(SIM_KEYS)
    known = set(own)
    for name in controller_names():
        known |= set(param_names(controller_class(name).Params))
    try:
        given = canonical_params(dict(world.controller))
    except ParamError as exc:
        raise ParamError(f"{world.source}: controller: {exc}") from None
    table = {}
    for (key, _), (name, value) in zip(world.controller, given.items(), strict=True):
        if name not in known:
            raise ParamError(f"{world.source}: controller.{key}: unknown parameter")
        if name in own:
            table[name] = value
    return table
