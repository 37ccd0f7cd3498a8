"""Episode-level parameters, and the split of ``--set`` overrides between the simulation and a controller."""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from ebapf_sim.controllers import ParamError, controller_class, controller_names, make_params, param_names
from ebapf_sim.controllers.registry import canonical_name, canonical_params, param_hint
from ebapf_sim.limits import LIMITS, check, describe
from ebapf_sim.validate import require_positive
from ebapf_sim.world import WorldSpec

MIN_BUDGET_STEPS = 4000
"""The smallest automatic step budget (the paper worlds' budget)."""

BUDGET_PERIMETERS = 2.0
"""The automatic budget lets the robot travel this many times the world's perimeter at its top speed."""

MAP_FORGET = ("auto", "on", "off")
"""The values of ``SimParams.map_forget``."""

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
        map_forget: whether the robots' maps forget what their beams see through (``on``), keep every
            hit (``off``: the paper's hits-only map), or ``auto``: forget in a world where something
            moves (movers, other robots), keep every hit in a static one. It is the deployment's
            setting, as a robot's costmap is configured for where it runs; the paper's results on
            static worlds are those of the hits-only map.
    """

    dt_s: float = 0.05
    substeps: int = 2
    cell_m: float = 0.0
    max_steps: int = 0
    map_forget: str = "auto"

    def __post_init__(self) -> None:
        require_positive(self, ("dt_s",))
        if not (self.cell_m >= 0.0 and math.isfinite(self.cell_m)):
            raise ValueError("cell_m: must be > 0 (or 0: automatic)")
        if self.substeps < 1:
            raise ValueError("substeps: must be an integer >= 1")
        if self.max_steps < 0:
            raise ValueError("max_steps: must be an integer >= 1 (or 0: automatic)")
        if self.map_forget not in MAP_FORGET:
            raise ValueError(f"map_forget: expected one of {', '.join(MAP_FORGET)}, got {self.map_forget!r}")

    def forgets(self, world: WorldSpec) -> bool:
        """Whether the maps forget in ``world`` (see ``map_forget``)."""
        return self.map_forget == "on" or (self.map_forget == "auto" and world.dynamic)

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
        if k == "map_forget":
            coerced[k] = str(v).lower() if isinstance(v, str) else ("on" if v is True else "off" if v is False else v)
            continue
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
            if k in LIMITS:  # the numbers (map_forget is a word)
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

    Checked: one substep must move the robot, and every mover, less than a robot's radius; the step budget
    (automatic or given) and the occupancy grid must stay within :data:`~ebapf_sim.limits.LIMITS`.
    """
    h = sim.dt_s / sim.substeps
    for i, agent in enumerate(world.agents):
        r, vmax = agent.robot.radius_m, agent.robot.max_speed_mps
        if vmax * h >= r:
            key = f"robots[{i}]" if world.multi_robot else "robot"
            raise ParamError(f"dt_s/substeps too large: {sim.dt_s:g} s / {sim.substeps} lets the robot of "
                             f"{world.source} ({key}.max_speed = {vmax:g} m/s, {key}.radius = {r:g} m) move more "
                             f"than its radius per substep; dt_s/substeps must be < {r / vmax:g} s")
    smallest = min(agent.robot.radius_m for agent in world.agents)
    for k, mover in enumerate(world.movers):  # a mover that jumps further than a robot's radius goes through it
        if mover.speed_mps * h >= smallest:
            raise ParamError(f"dt_s/substeps too large: {sim.dt_s:g} s / {sim.substeps} lets movers[{k}] of "
                             f"{world.source} (speed = {mover.speed_mps:g} m/s) move more than a robot's radius "
                             f"({smallest:g} m) per substep, through the robot; dt_s/substeps must be < "
                             f"{smallest / mover.speed_mps:g} s")
    vmax = world.robot.max_speed_mps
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
    robots = len(world.agents)
    ray_steps = budget * world.sensor.rays * robots
    if not LIMITS["recorded_ray_steps"].accepts(ray_steps):
        each = f" × {robots} robots" if robots > 1 else ""
        raise ParamError(f"--record: {budget:,} steps × {world.sensor.rays} rays{each} = {ray_steps:,} recorded "
                         f"ray-steps ({world.source}); {describe('recorded_ray_steps')}: lower max_steps or "
                         "sensor.rays")


def fleet_params(controllers: list[str], overrides: Mapping[str, Any] | None,
                 world: WorldSpec) -> tuple[SimParams, list[Any]]:
    """:func:`split_params` for a fleet whose robots run ``controllers`` (one name per robot).

    Each override goes to the controllers that have it (and to the simulation); a key that no
    controller of the fleet (nor the simulation) has is an error, as for one robot.
    """
    given = canonical_params(overrides)
    distinct = list(dict.fromkeys(controllers))
    owned: dict[str, set[str]] = {n: set(param_names(controller_class(n).Params)) | set(SIM_KEYS) for n in distinct}
    for key in given:
        if not any(key in keys for keys in owned.values()):
            split_params(distinct[0], {key: given[key]}, world)  # raises the usual one-line error
    per_name = {n: split_params(n, {k: v for k, v in given.items() if k in owned[n]}, world) for n in distinct}
    sim = per_name[distinct[0]][0]
    return sim, [per_name[n][1] for n in controllers]


def sim_params(overrides: Mapping[str, Any] | None, world: WorldSpec | None = None) -> SimParams:
    """The :class:`SimParams` of a controller that is not named (an instance): the world's ``[controller]``
    table's simulation keys, then ``overrides``, which must all be simulation keys (a :class:`ParamError`
    names the first that is not: an instance has its parameters already)."""
    for key in overrides or {}:
        if canonical_name(key) not in SIM_KEYS:
            raise ParamError(f"{key}: not a simulation parameter{param_hint(key, SIM_KEYS)}; a controller "
                             f"instance has its parameters already (make_controller(name, {{...}})), or give its name")
    sim, _ = split_params("apf", overrides, world)  # (the table's controller keys are checked, then dropped)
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
