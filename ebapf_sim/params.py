"""Episode-level parameters, and the split of ``--set`` overrides between the simulation and a controller."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from ebapf_sim.controllers import ParamError, controller_class, controller_names, make_params, param_names
from ebapf_sim.controllers.registry import canonical_name, canonical_params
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
    merged: dict[str, Any] = _world_table(controller, world) if world is not None else {}
    merged.update(canonical_params(overrides))
    sim_kw = {k: merged.pop(k) for k in list(merged) if k in SIM_KEYS}
    coerced = {}
    for k, v in sim_kw.items():
        if k == "map_forget":
            coerced[k] = str(v).lower() if isinstance(v, str) else ("on" if v is True else "off" if v is False else v)
            continue
        typ = int if k in ("substeps", "max_steps") else float
        ok = isinstance(v, str) or (isinstance(v, int | float) and not isinstance(v, bool)
                                    and (typ is float or float(v).is_integer()))
        try:
            if not ok:
                raise ValueError
            coerced[k] = typ(v)
        except ValueError:
            raise ParamError(f"{k}: expected {typ.__name__}, got {v!r}") from None
    try:
        sim = SimParams(**coerced)
    except ValueError as exc:
        raise ParamError(str(exc)) from None
    return sim, make_params(controller, merged)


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
