"""Checks shared by the tests and the tools: the registry-wide controller check and the golden episodes.

:func:`check_controller` is to a controller what Gymnasium's ``check_env`` is to an environment: it
builds the registered controller, drives it through a short episode that meets an equilibrium (a
robot, a round obstacle and the goal on one line, built here, no world file needed), checks the
``reset``/``act``/``field_image`` contract at every step (before the physics uses the force) and
``counters()`` against the event log, and runs the episode twice more with the same seed (once on a
fresh :class:`~ebapf_sim.episode.Episode`, once on a reset one) to check that trajectory, forces,
events and result agree bit for bit. A broken contract raises :class:`ControllerCheckError` naming
the controller, the step and the field.

The golden episodes (:data:`CASES`, :func:`record_case`, :func:`diff_golden`) are fixed-seed recorded
runs compared with ``tests/goldens/*.json``; ``tools/update_goldens.py`` rewrites them.
"""

from __future__ import annotations

import dataclasses
import difflib
import json
import math
import pathlib
from dataclasses import dataclass
from typing import Any

import numpy as np

from ebapf_sim.controllers import controller_class, make_controller
from ebapf_sim.episode import Episode, run_episode
from ebapf_sim.recording import RerunRecorder, read_recording
from ebapf_sim.types import (
    Command,
    Controller,
    ControlTrace,
    Event,
    FieldImage,
    Observation,
    TaskInfo,
    VirtualSource,
    Viz,
)
from ebapf_sim.world import WorldSpec, load_world, world_from_dict

ROOT = pathlib.Path(__file__).resolve().parent.parent
"""The checkout holding ``worlds/`` and ``tests/goldens/`` (the goldens are not package data)."""
GOLDEN_DIR = ROOT / "tests" / "goldens"
SAMPLE_EVERY = 25
"""A golden keeps every this-many-th trajectory sample (and the last one)."""
POSITION_TOL_M = 1e-6
"""Golden positions are rounded to this and must agree within it."""

CHECK_STEPS = 400
"""Step budget of the check episode (APF stalls at step 100; the others reach the goal within it)."""

_FORCE_FIELDS = ("f_att", "f_rep", "f_src", "f_total")


class ControllerCheckError(AssertionError):
    """A controller broke its contract: ``str()`` names the controller, where, and what."""


def check_world() -> WorldSpec:
    """The check episode's world: start, a round obstacle and the goal on one line (an equilibrium)."""
    return world_from_dict({
        "name": "check-collinear", "bounds": [0.0, 0.0, 10.0, 6.1],
        "robot": {"start": [1.05, 3.05], "radius": 0.25},
        "goal": {"position": [9.05, 3.05], "tolerance": 0.3},
        "obstacles": [{"circle": {"center": [5.05, 3.05], "radius": 0.8}}],
    }, source="ebapf_sim.testing.check_world")


@dataclass(frozen=True)
class Rollout:
    """What one seeded episode produced, for bit-for-bit comparison.

    ``trajectory`` is the robot's position after every step (row 0: the start), ``forces`` the
    commanded force of every step, ``events`` the event log as dicts, ``result`` the result object
    without its wall time.
    """

    trajectory: np.ndarray
    forces: np.ndarray
    events: tuple[dict[str, Any], ...]
    result: dict[str, Any]

    def differences(self, other: Rollout) -> list[str]:
        """Where ``other`` differs from this rollout (empty when identical bit for bit)."""
        out = []
        for name in ("trajectory", "forces"):
            a, b = getattr(self, name), getattr(other, name)
            if a.shape != b.shape:
                out.append(f"{name}: {a.shape[0]} rows vs {b.shape[0]}")
            elif not np.array_equal(a, b):
                k = int(np.flatnonzero(np.any(a != b, axis=1))[0])
                out.append(f"{name}: first differs at step {k}: {a[k].tolist()} vs {b[k].tolist()}")
        if self.events != other.events:
            k = next((i for i, (x, y) in enumerate(zip(self.events, other.events, strict=False)) if x != y),
                     min(len(self.events), len(other.events)))
            out.append(f"events: first differ at event {k} of {len(self.events)} vs {len(other.events)}")
        keys = sorted(k for k in set(self.result) | set(other.result) if self.result.get(k) != other.result.get(k))
        out += [f"result.{k}: {self.result.get(k)!r} vs {other.result.get(k)!r}" for k in keys]
        return out


def rollout(controller: str, *, seed: int = 0, world: WorldSpec | None = None, max_steps: int = CHECK_STEPS,
            episode: Episode | None = None) -> Rollout:
    """Run ``controller`` for at most ``max_steps`` from ``seed`` (on ``episode`` after a reset, if given)."""
    ep = episode or Episode(world or check_world(), controller, seed=seed, max_steps=max_steps)
    ep.reset(seed=seed)
    forces = []
    done = False
    while not done:
        out = ep.step()
        forces.append(np.asarray(out.command.force, dtype=float))
        done = out.terminated or out.truncated
    res = ep.result()
    result = {k: v for k, v in res.as_dict().items() if k != "wall_time_s"}
    return Rollout(trajectory=res.trajectory, forces=np.array(forces).reshape(-1, 2),
                   events=tuple(e.as_dict() for e in res.events), result=result)


def check_controller(name: str, *, seed: int = 0, world: WorldSpec | None = None,
                     max_steps: int = CHECK_STEPS) -> dict[str, Any]:
    """Check the registered controller ``name``: its contract at every step, and determinism.

    Returns the check episode's result object (so a caller can see that it met an equilibrium).
    Raises :class:`ControllerCheckError` at the first broken rule.
    """
    world = world or check_world()
    cls = controller_class(name)
    _require(getattr(cls, "name", None) == name, name, "class", f"name attribute is {getattr(cls, 'name', None)!r}")
    params_cls = getattr(cls, "Params", None)
    _require(params_cls is not None and dataclasses.is_dataclass(params_cls), name, "Params",
             "missing or not a dataclass")
    _require(params_cls.__dataclass_params__.frozen, name, "Params", "not frozen")
    ctrl = make_controller(name)
    _require(isinstance(ctrl, Controller), name, "class", "does not implement the Controller protocol")
    _require(isinstance(ctrl.params, params_cls), name, "params", f"is a {type(ctrl.params).__name__}")

    ep = Episode(world, _Checked(ctrl, name), seed=seed, max_steps=max_steps)
    ep.reset(seed=seed)
    done = False
    while not done:
        out = ep.step()
        done = out.terminated or out.truncated
    counters = ctrl.counters()
    _check_counters(name, counters)
    res = ep.result()
    kinds = [e.kind for e in res.events]
    for key, kind in (("equilibria", "equilibrium"), ("sources_injected", "source_injected")):
        _require(counters[key] == kinds.count(kind), name, f"counters()[{key!r}]",
                 f"{counters[key]} but the episode logged {kinds.count(kind)} {kind} events")
    result = res.as_dict()

    fresh = rollout(name, seed=seed, world=world, max_steps=max_steps)
    again = rollout(name, seed=seed, world=world, max_steps=max_steps)
    reused = rollout(name, seed=seed, max_steps=max_steps, episode=ep)
    for label, other in (("a second fresh run", again), ("a reset episode", reused)):
        problems = fresh.differences(other)
        _require(not problems, name, "determinism", f"{label} with seed {seed} differs: " + "; ".join(problems))
    return result


class _Checked:
    """A controller that checks what the wrapped one returns before the episode uses it."""

    def __init__(self, inner: Controller, name: str):
        self.inner = inner
        self.label = name
        self.name = inner.name
        self.params = inner.params

    def reset(self, *, rng: np.random.Generator, task: TaskInfo) -> None:
        _require(self.inner.reset(rng=rng, task=task) is None, self.label, "reset", "returned a value")

    def act(self, obs: Observation) -> tuple[Command, ControlTrace]:
        out = self.inner.act(obs)
        _require(isinstance(out, tuple) and len(out) == 2, self.label, f"act() at step {obs.step}",
                 "did not return (Command, ControlTrace)")
        cmd, trace = out
        _check_command(self.label, cmd, obs.step)
        _check_trace(self.label, trace, obs.step)
        if obs.step == 0 or trace.equilibrium or trace.sources_changed:
            _check_field_image(self.label, self.inner.field_image(obs), obs.step)
        return cmd, trace

    def field_image(self, obs: Observation) -> FieldImage | None:
        return self.inner.field_image(obs)

    def counters(self) -> dict[str, int]:
        return self.inner.counters()


def _require(ok: bool, name: str, where: str, what: str) -> None:
    if not ok:
        raise ControllerCheckError(f"controller {name!r}: {where}: {what}")


def _vector(value: Any) -> bool:
    return (isinstance(value, np.ndarray) and value.shape == (2,) and value.dtype.kind == "f"
            and bool(np.all(np.isfinite(value))))


def _check_command(name: str, cmd: Any, step: int) -> None:
    _require(isinstance(cmd, Command), name, f"act() at step {step}", f"returned a {type(cmd).__name__}, not a Command")
    _require(_vector(cmd.force), name, f"act() at step {step}", f"force {cmd.force!r} is not a finite float (2,) array")
    _require(isinstance(cmd.give_up, bool), name, f"act() at step {step}", "give_up is not a bool")


def _check_trace(name: str, trace: Any, step: int) -> None:
    where = f"act() at step {step}"
    _require(isinstance(trace, ControlTrace), name, where, f"trace is a {type(trace).__name__}, not a ControlTrace")
    for f in _FORCE_FIELDS:
        _require(_vector(getattr(trace, f)), name, where, f"trace.{f} is not a finite float (2,) array")
    c = trace.clearance_m
    _require(isinstance(c, float) and not math.isnan(c), name, where, f"trace.clearance_m = {c!r}")
    _require(isinstance(trace.equilibrium, bool) and isinstance(trace.sources_changed, bool), name, where,
             "trace.equilibrium / trace.sources_changed are not bools")
    _require(isinstance(trace.events, tuple) and all(isinstance(e, Event) and e.step == step for e in trace.events),
             name, where, "trace.events is not a tuple of this step's Events")
    _require(isinstance(trace.sources, tuple) and all(isinstance(s, VirtualSource) for s in trace.sources),
             name, where, "trace.sources is not a tuple of VirtualSource")
    _require(trace.viz is None or isinstance(trace.viz, Viz), name, where, "trace.viz is neither None nor a Viz")


def _check_field_image(name: str, img: Any, step: int) -> None:
    where = f"field_image() at step {step}"
    if img is None:
        return
    _require(isinstance(img, FieldImage), name, where, f"returned a {type(img).__name__}")
    shapes = {img.u.shape, img.fx.shape, img.fy.shape}
    _require(len(shapes) == 1 and img.u.ndim == 2, name, where, f"u/fx/fy shapes {sorted(shapes)}")
    _require(all(bool(np.all(np.isfinite(a))) for a in (img.u, img.fx, img.fy)), name, where, "non-finite values")
    _require(img.cell_m > 0, name, where, f"cell_m = {img.cell_m!r}")


def _check_counters(name: str, counters: Any) -> None:
    _require(isinstance(counters, dict), name, "counters()", f"returned a {type(counters).__name__}")
    for key in ("equilibria", "sources_injected"):
        v = counters.get(key)
        _require(isinstance(v, int) and not isinstance(v, bool) and v >= 0, name, "counters()",
                 f"{key} = {v!r} (needs an int >= 0)")


# -- golden episodes ------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Case:
    """One golden episode."""

    world: str  # file stem in worlds/
    controller: str
    seed: int = 0

    @property
    def world_path(self) -> pathlib.Path:
        return ROOT / "worlds" / f"{self.world}.toml"

    @property
    def golden_path(self) -> pathlib.Path:
        return GOLDEN_DIR / f"{self.world}_{self.controller}_seed{self.seed}.json"

    @property
    def id(self) -> str:
        return self.golden_path.stem


CASES = (
    Case("paper_collinear", "ebapf"),
    Case("paper_wall_gap", "ebapf"),
    Case("paper_wall_gap", "apf"),
    Case("paper_complex", "ebapf"),
    Case("u_trap", "ebapf"),
    Case("pillars_narrow", "ebapf"),
)


def record_case(case: Case, rrd_path: pathlib.Path) -> dict[str, Any]:
    """Run ``case`` recorded to ``rrd_path`` and build its golden from the recording read back.

    The golden holds the trajectory every :data:`SAMPLE_EVERY` steps (rounded to 1e-6 m), the event
    list ``(step, kind)`` and the outcome counts, all read back from the recording; ``_check`` holds
    the step count the loop itself returned.
    """
    world = load_world(case.world_path)
    result = run_episode(world, case.controller, seed=case.seed, recorder=RerunRecorder(rrd_path))
    data = read_recording(rrd_path)
    keep = (data.steps % SAMPLE_EVERY == 0) | (data.steps == data.steps[-1])
    trajectory = [[int(s), round(float(x), 6), round(float(y), 6)]
                  for s, (x, y) in zip(data.steps[keep], data.positions[keep], strict=True)]
    res = data.properties["result"]
    return {
        "world": case.world, "controller": case.controller, "seed": case.seed, "sample_every": SAMPLE_EVERY,
        "counts": {"steps": int(res["steps"]), "equilibria": int(res["equilibria"]),
                   "sources": int(res["sources_injected"]), "collisions": int(res["collisions"]),
                   "reached_goal": bool(res["reached_goal"]), "outcome": str(res["outcome"])},
        "events": [[int(e["step"]), str(e["kind"])] for e in data.events],
        "trajectory": trajectory,
        "_check": {"result_steps": result.steps},
    }


def load_golden(case: Case) -> dict[str, Any]:
    """The stored golden of ``case``."""
    return json.loads(case.golden_path.read_text())


def diff_golden(old: dict[str, Any], new: dict[str, Any]) -> list[str]:
    """Readable differences between two goldens (empty when they agree within tolerance)."""
    out = []
    for key in sorted(set(old["counts"]) | set(new["counts"])):
        a, b = old["counts"].get(key), new["counts"].get(key)
        if a != b:
            out.append(f"counts.{key}: {a} -> {b}")
    out += _trajectory_diff(old["trajectory"], new["trajectory"])
    if old["events"] != new["events"]:
        lines = difflib.unified_diff([f"{s:6d} {k}" for s, k in old["events"]],
                                     [f"{s:6d} {k}" for s, k in new["events"]],
                                     "golden events", "new events", lineterm="", n=1)
        out.append("events differ:\n" + "\n".join(lines))
    return out


def _trajectory_diff(old: list[list[float]], new: list[list[float]]) -> list[str]:
    a, b = {int(s): (x, y) for s, x, y in old}, {int(s): (x, y) for s, x, y in new}
    for step in sorted(set(a) & set(b)):
        d = float(np.hypot(a[step][0] - b[step][0], a[step][1] - b[step][1]))
        if d > POSITION_TOL_M + 1e-9:
            return [f"trajectory diverges first at step {step}: golden ({a[step][0]:.6f}, {a[step][1]:.6f}) "
                    f"vs now ({b[step][0]:.6f}, {b[step][1]:.6f}), {d:.3g} m apart"]
    if set(a) != set(b):
        return [f"trajectory samples differ: golden has {len(a)} (last step {max(a)}), "
                f"now {len(b)} (last step {max(b)})"]
    return []


__all__ = ["CASES", "CHECK_STEPS", "GOLDEN_DIR", "POSITION_TOL_M", "SAMPLE_EVERY", "Case", "ControllerCheckError",
           "Rollout", "check_controller", "check_world", "diff_golden", "load_golden", "record_case", "rollout"]
