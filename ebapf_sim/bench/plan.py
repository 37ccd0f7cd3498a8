"""What a sweep runs: suites of world files, parameter sets, and the validated :class:`Task` list.

Overrides (``--set`` and ``--grid`` keys) apply to every controller that has the parameter (and to
all of them for the simulation keys of :class:`~ebapf_sim.params.SimParams`); a key that no selected
controller knows is an error. So a grid over an EB-APF-only parameter runs plain APF once, not once
per grid value. Keys may be aliases (``R`` for ``source_offset_m``:
:data:`~ebapf_sim.controllers.registry.PARAM_ALIASES`); tasks and rows carry the canonical names.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ebapf_sim.controllers import ParamError, controller_class, param_names
from ebapf_sim.controllers.registry import canonical_name, canonical_params, param_hint
from ebapf_sim.episode import RESULT_FIELDS, SIM_KEYS, split_params
from ebapf_sim.optimal import optimal_length
from ebapf_sim.validate import did_you_mean
from ebapf_sim.world import WorldSpec

ROW_FIELDS = (*RESULT_FIELDS, "params", "error")
"""Columns of a result row, in file order: the episode result, ``params`` (:func:`params_json` of the
overrides) and ``error`` (``None``, or ``"ExcType: message"`` when the episode raised)."""

SUITES = ("paper", "traps", "moving", "all")
"""``paper``: the static ``worlds/paper_*.toml``; ``traps``: every other static world file except
``gen_*``; ``moving``: the world files with ``[[movers]]`` or ``[[robots]]``; ``all``: the three."""


class BenchError(ValueError):
    """A bad sweep definition (world set, grid, backend, output file). ``str()`` is one line for the user."""


def suite_files(suite: str, directory: Path) -> list[Path]:
    """The world files of a suite, sorted by name.

    Args:
        suite: ``paper``, ``traps`` or ``all`` (see :data:`SUITES`).
        directory: the worlds directory.

    Raises:
        BenchError: on an unknown suite, a missing directory or an empty suite.
    """
    if suite not in SUITES:
        raise BenchError(f"--suite {suite!r}: unknown suite{did_you_mean(suite, SUITES)}; "
                         f"choose from {', '.join(SUITES)}")
    if not directory.is_dir():
        raise BenchError(f"{directory}: no worlds directory")
    files = sorted(directory.glob("*.toml"))
    moving = [f for f in files if not f.name.startswith("gen_") and _moves(f)]
    paper = [f for f in files if f.name.startswith("paper_") and f not in moving]
    traps = [f for f in files if not f.name.startswith(("paper_", "gen_")) and f not in moving]
    chosen = {"paper": paper, "traps": traps, "moving": moving, "all": paper + traps + moving}[suite]
    if not chosen:
        raise BenchError(f"--suite {suite}: no world files in {directory}")
    return chosen


def _moves(path: Path) -> bool:
    """Whether a world file has movers or several robots (a table header line; read, not parsed)."""
    try:
        lines = path.read_text(encoding="utf-8", errors="replace").splitlines()
    except OSError:
        return False
    return any(line.strip().startswith(("[[movers]]", "[[robots]]")) for line in lines)


def param_sets(sets: Mapping[str, Any] | None, grid: Mapping[str, Sequence[Any]] | None) -> list[dict[str, Any]]:
    """The parameter sets of a sweep: ``sets`` combined with every point of the ``grid`` product.

    Args:
        sets: overrides shared by every set (``--set``).
        grid: per key, the values to sweep (``--grid k=v1,v2``); keys vary in the given order,
            the last fastest.

    Returns:
        One dict per grid point (a single ``dict(sets)`` without a grid).

    Raises:
        BenchError: when a key is both set and swept (under either of its names), or a grid key has
            no values.
    """
    sets, grid = dict(sets or {}), dict(grid or {})
    set_names = {canonical_name(k) for k in sets}
    for key, values in grid.items():
        if canonical_name(key) in set_names:
            raise BenchError(f"--grid {key}: also given with --set")
        if not values:
            raise BenchError(f"--grid {key}: needs at least one value")
    return [{**sets, **dict(zip(grid, combo, strict=True))} for combo in itertools.product(*grid.values())]


def controller_keys(controller: str) -> frozenset[str]:
    """Canonical parameter names an override may set for ``controller`` (its own and the simulation's)."""
    return frozenset(SIM_KEYS) | frozenset(param_names(controller_class(controller).Params))


def check_keys(controllers: Sequence[str], keys: Iterable[str]) -> None:
    """Raise :class:`ParamError` for a key that none of ``controllers`` (nor the simulation) knows."""
    known = frozenset().union(*(controller_keys(c) for c in controllers))
    for key in keys:
        if canonical_name(key) not in known:
            raise ParamError(f"{key}: unknown parameter for controllers {', '.join(controllers)}"
                             f"{param_hint(key, sorted(known))}")


def params_json(overrides: Mapping[str, Any]) -> str:
    """The canonical compact JSON of overrides (sorted keys, no spaces): a row's ``params``."""
    return json.dumps(dict(overrides), sort_keys=True, separators=(",", ":"))


def canonical_overrides(controller: str, overrides: Mapping[str, Any], world: WorldSpec | None = None
                        ) -> tuple[tuple[str, Any], ...]:
    """The overrides that apply to ``controller``, validated and typed, as sorted ``(key, value)`` pairs.

    ``kr=2`` and ``kr=2.0`` give the same pairs, hence the same row identity, and so do ``R=1`` and
    ``source_offset_m=1``: the keys are canonical names.

    Raises:
        ParamError: on a bad value, or an alias given with its canonical name.
    """
    mine = {k: v for k, v in canonical_params(overrides).items() if k in controller_keys(controller)}
    sim, ctrl = split_params(controller, mine, world)
    return tuple(sorted((k, getattr(sim if k in SIM_KEYS else ctrl, k)) for k in mine))


@dataclass(frozen=True, slots=True)
class Task:
    """One episode of a sweep (picklable: it travels to worker processes and Ray workers).

    Attributes:
        world: the world itself, so that workers need no world files.
        controller: registered controller name.
        seed: episode seed.
        overrides: canonical overrides (:func:`canonical_overrides`).
        optimal_length_m: the world's optimal path length, computed once per world (robot 0's in a
            ``[[robots]]`` world; each robot's is in ``robot_optimal_m``). The reference ignores movers
            and the other robots: it is the shortest path among the static obstacles.
    """

    world: WorldSpec
    controller: str
    seed: int
    overrides: tuple[tuple[str, Any], ...] = ()
    optimal_length_m: float | None = None
    robot_optimal_m: tuple[float | None, ...] = ()

    def optimal_for(self, robot: int) -> float | None:
        """The optimal path length of robot ``robot``'s task."""
        return self.robot_optimal_m[robot] if self.robot_optimal_m else self.optimal_length_m

    @property
    def params(self) -> str:
        """The row's ``params`` column."""
        return params_json(dict(self.overrides))

    @property
    def key(self) -> tuple[str, str, int, str]:
        """(world, controller, seed, params): what identifies the task's row."""
        return self.world.name, self.controller, self.seed, self.params


def plan_tasks(worlds: Sequence[WorldSpec], controllers: Sequence[str], seeds: Sequence[int],
               sets: Sequence[Mapping[str, Any]] = ({},), *, optimal: bool = True) -> list[Task]:
    """Every (world, controller, seed, parameter set) once, validated before anything runs.

    Args:
        worlds: the worlds (names must be unique).
        controllers: registered controller names.
        seeds: episode seeds.
        sets: parameter sets (:func:`param_sets`).
        optimal: compute each world's optimal path length (once per world) for the rows (:func:`with_optimal`).

    Returns:
        The tasks, world by world, then controller, parameter set and seed; duplicates (a grid
        over a key a controller does not have) appear once.

    Raises:
        ParamError: on an unknown controller, an unknown key or a bad value.
        BenchError: on two different worlds with the same name.
    """
    for c in controllers:
        controller_class(c)
    check_keys(controllers, {k for s in sets for k in s})
    by_name: dict[str, WorldSpec] = {}
    for w in worlds:
        if _anonymous(by_name.setdefault(w.name, w)) != _anonymous(w):
            raise BenchError(f"two different worlds are named {w.name!r} ({by_name[w.name].source}, {w.source})")
    tasks: dict[tuple[str, str, int, str], Task] = {}
    for w in by_name.values():
        for c in controllers:
            for s in sets:
                overrides = canonical_overrides(c, s, w)
                for seed in seeds:
                    t = Task(w, c, int(seed), overrides)
                    tasks.setdefault(t.key, t)
    return with_optimal(list(tasks.values())) if optimal else list(tasks.values())


def with_optimal(tasks: Sequence[Task]) -> list[Task]:
    """``tasks`` with their world's optimal path lengths (each world's computed once; every robot's in a
    ``[[robots]]`` world): the slow part of a plan, so a caller may check the plan first and say it is coming."""
    per_world: dict[str, tuple[float | None, ...]] = {}
    out = []
    for t in tasks:
        w = t.world
        if w.name not in per_world:
            per_world[w.name] = tuple(optimal_length(w.solo(k)) for k in range(len(w.agents)))
        per_robot = per_world[w.name]
        out.append(dataclasses.replace(t, optimal_length_m=per_robot[0],
                                       robot_optimal_m=per_robot if w.multi_robot else ()))
    return out


def _anonymous(world: WorldSpec) -> WorldSpec:
    return dataclasses.replace(world, source="")
