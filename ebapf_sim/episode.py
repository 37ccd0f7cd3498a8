"""The episode loop: sense -> map -> field -> control -> physics -> record."""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ebapf_sim.controllers import ParamError, controller_class, controller_names, make_params
from ebapf_sim.grid import OccupancyGrid
from ebapf_sim.optimal import optimal_length
from ebapf_sim.physics import Simulation
from ebapf_sim.sensors import RangeSensor
from ebapf_sim.types import Controller, Event, NullRecorder, Observation, Recorder, StepRecord, TaskInfo
from ebapf_sim.validate import require_positive
from ebapf_sim.world import WorldSpec

RESULT_FIELDS = ("world", "controller", "seed", "reached_goal", "outcome", "steps", "sim_time_s", "path_length_m",
                 "optimal_length_m", "collisions", "min_clearance_m", "equilibria", "sources_injected",
                 "wall_time_s")


@dataclass(frozen=True, slots=True, kw_only=True)
class SimParams:
    """Episode-level parameters (settable with ``--set`` like the controller's).

    Attributes:
        dt: control period (s).
        substeps: fixed pymunk steps per control period.
        cell: occupancy-grid cell size (m).
        max_steps: control steps before the episode times out.
    """

    dt: float = 0.05
    substeps: int = 2
    cell: float = 0.1
    max_steps: int = 4000

    def __post_init__(self) -> None:
        require_positive(self, ("dt", "cell"))
        for name in ("substeps", "max_steps"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name}: must be an integer >= 1")


SIM_KEYS = tuple(f.name for f in dataclasses.fields(SimParams))


def split_params(controller: str, overrides: Mapping[str, Any] | None,
                 world: WorldSpec | None = None) -> tuple[SimParams, Any]:
    """Validated ``(SimParams, controller params)`` from the world's ``[controller]`` table and overrides.

    Keys naming a :class:`SimParams` field go to the simulation, the rest to the controller.
    Raises :class:`ParamError` with a one-line message on an unknown key or a bad value.
    """
    merged: dict[str, Any] = _world_table(controller, world) if world is not None else {}
    merged.update(overrides or {})
    sim_kw = {k: merged.pop(k) for k in list(merged) if k in SIM_KEYS}
    coerced = {}
    for k, v in sim_kw.items():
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


def _world_table(controller: str, world: WorldSpec) -> dict[str, Any]:
    """The world's ``[controller]`` table, keeping the keys this controller (or the simulation) has.

    A key some other registered controller has is skipped (a world may tune EB-APF and still be run
    with classical APF); a key no controller has is an error naming the world file.
    """
    own = {f.name for f in dataclasses.fields(controller_class(controller).Params)} | set(SIM_KEYS)
    known = set(own)
    for name in controller_names():
        known |= {f.name for f in dataclasses.fields(controller_class(name).Params)}
    table = {}
    for key, value in world.controller:
        if key not in known:
            raise ParamError(f"{world.source}: controller.{key}: unknown parameter")
        if key in own:
            table[key] = value
    return table


@dataclass(slots=True, kw_only=True)
class EpisodeResult:
    """The outcome of one episode (``as_dict`` gives the documented result object)."""

    world: str
    controller: str
    seed: int
    reached_goal: bool
    outcome: str
    steps: int
    sim_time_s: float
    path_length_m: float
    optimal_length_m: float | None
    collisions: int
    min_clearance_m: float
    equilibria: int
    sources_injected: int
    wall_time_s: float
    trajectory: np.ndarray = field(repr=False)
    events: list[Event] = field(repr=False, default_factory=list)
    params: dict[str, Any] = field(repr=False, default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in RESULT_FIELDS}


def run_episode(world: WorldSpec, controller: str | Controller = "ebapf", *, seed: int = 0,
                params: Mapping[str, Any] | None = None, max_steps: int | None = None,
                recorder: Recorder | None = None, on_step: Callable[[int], None] | None = None,
                compute_optimal: bool = True) -> EpisodeResult:
    """Run one episode of ``controller`` in ``world``.

    Args:
        world: the scenario.
        controller: a registered controller name, or a Controller instance (then ``params`` only
            sets :class:`SimParams` keys).
        seed: seeds one ``SeedSequence``; its children drive sensor noise and the controller.
        params: ``--set``-style overrides (strings or values) for the simulation and controller.
        max_steps: overrides ``SimParams.max_steps``.
        recorder: a sink called every step (default: records nothing).
        on_step: called with the step index after every step (progress bars).
        compute_optimal: fill ``optimal_length_m`` with the shortest-path reference.

    Same world, controller, parameters and seed give the same result and trajectory, bit for bit.
    """
    if isinstance(controller, str):
        sim_p, ctrl_p = split_params(controller, params, world)
        ctrl: Controller = controller_class(controller)(ctrl_p)
    else:
        sim_p, _ = split_params("apf", {k: v for k, v in (params or {}).items() if k in SIM_KEYS})
        ctrl = controller
    if max_steps is not None:
        sim_p = dataclasses.replace(sim_p, max_steps=int(max_steps))
    rec = recorder if recorder is not None else NullRecorder()
    recording = type(rec) is not NullRecorder  # skip building step records nobody reads
    sensor_ss, ctrl_ss = np.random.SeedSequence(seed).spawn(2)
    noise_rng = np.random.default_rng(sensor_ss)
    ctrl_rng = np.random.default_rng(ctrl_ss)

    robot = world.robot
    sim = Simulation(world, dt=sim_p.dt, substeps=sim_p.substeps)
    sensor = RangeSensor(rays=world.sensor.rays, range_m=world.sensor.range_m, fov_deg=world.sensor.fov_deg,
                         noise_std_m=world.sensor.noise_std_m, edges=world.edges(), bounds=world.bounds)
    grid = OccupancyGrid(world.bounds, sim_p.cell)
    goal = np.array(world.goal.position, dtype=float)
    task = TaskInfo(goal=goal, goal_tolerance_m=world.goal.tolerance_m, robot_radius_m=robot.radius_m,
                    robot_mass_kg=robot.mass_kg, max_speed_mps=robot.max_speed_mps, max_force_n=robot.max_force_n,
                    dt_s=sim_p.dt, bounds=world.bounds)
    ctrl.reset(rng=ctrl_rng, task=task)
    all_params = {**dataclasses.asdict(sim_p), **_params_of(ctrl)}
    rec.begin(world, {"controller": ctrl.name, "seed": seed, "params": all_params})

    heading = math.radians(robot.heading_deg)
    turns_with_motion = world.sensor.fov_deg < 360.0  # a 360-degree sensor's beams stay fixed in the world
    traj = np.empty((sim_p.max_steps + 1, 2))
    events: list[Event] = []
    tol = world.goal.tolerance_m
    min_clear = math.inf
    path = 0.0
    outcome = "timeout"
    step = 0
    contacts_seen = 0
    t0 = time.perf_counter()
    pos = sim.position
    traj[0] = pos
    try:
        while True:
            vel = sim.velocity
            clear = sim.clearance()
            min_clear = min(min_clear, clear)
            dist = math.hypot(pos[0] - goal[0], pos[1] - goal[1])
            if dist <= tol:
                outcome = "reached_goal"
                events.append(Event("goal_reached", step, (float(pos[0]), float(pos[1])),
                                    f"goal reached after {step} steps"))
                break
            if step >= sim_p.max_steps:
                events.append(Event("timeout", step, (float(pos[0]), float(pos[1])),
                                    f"gave up: max_steps = {sim_p.max_steps} reached"))
                break
            speed = math.hypot(vel[0], vel[1])
            if turns_with_motion and speed > 0.05:  # the sensor looks where the robot goes
                heading = math.atan2(vel[1], vel[0])
            scan = sensor.scan(pos, heading, noise_rng)
            new_cells = grid.integrate(scan)
            obs = Observation(step=step, time_s=step * sim_p.dt, position=pos, velocity=vel, scan=scan, grid=grid,
                              new_cells=new_cells)
            cmd, trace = ctrl.act(obs)
            step_events = list(trace.events)
            if cmd.give_up:
                step_events.append(Event("gave_up", step, (float(pos[0]), float(pos[1])),
                                         f"{ctrl.name} gave up at an equilibrium"))
            sim.step(cmd.force)
            if sim.contacts != contacts_seen:
                contacts_seen = sim.contacts
                step_events.append(Event("contact", step, (float(pos[0]), float(pos[1])),
                                         f"contact #{contacts_seen} with an obstacle"))
            events.extend(step_events)
            if recording:
                wants = rec.wants_field(step, new_cells > 0, trace.sources_changed)
                fimg = ctrl.field_image(obs) if wants else None
                rec.log_step(StepRecord(step=step, time_s=step * sim_p.dt, position=pos, velocity=vel, scan=scan,
                                        command=cmd, trace=dataclasses.replace(trace, events=tuple(step_events)),
                                        distance_to_goal_m=dist, true_clearance_m=clear, contacts=sim.contacts,
                                        grid=grid, grid_changed=new_cells > 0, field=fimg))
            new_pos = sim.position
            path += math.hypot(new_pos[0] - pos[0], new_pos[1] - pos[1])
            pos = new_pos
            step += 1
            traj[step] = pos
            if on_step is not None:
                on_step(step)
            if cmd.give_up:
                outcome = "stalled"
                break
    except KeyboardInterrupt:
        outcome = "interrupted"
        raise
    finally:
        wall = time.perf_counter() - t0
        result = EpisodeResult(
            world=world.name, controller=ctrl.name, seed=seed, reached_goal=outcome == "reached_goal",
            outcome=outcome, steps=step, sim_time_s=round(step * sim_p.dt, 9), path_length_m=path,
            optimal_length_m=None, collisions=sim.contacts, min_clearance_m=min_clear,
            equilibria=getattr(ctrl, "equilibria", 0), sources_injected=getattr(ctrl, "sources_injected", 0),
            wall_time_s=wall, trajectory=traj[: step + 1].copy(), events=events, params=all_params)
        rec.end(result.as_dict(), events)
    if compute_optimal:
        result.optimal_length_m = optimal_length(world)
    return result


def _params_of(ctrl: Any) -> dict[str, Any]:
    p = getattr(ctrl, "params", None)
    if p is not None and dataclasses.is_dataclass(p):
        return dataclasses.asdict(p)
    return {}
