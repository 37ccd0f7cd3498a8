"""The episode: sense -> map -> control -> physics -> record, one step at a time.

:class:`Episode` is the stepping API (Gymnasium-shaped: ``reset`` then ``step`` until ``terminated``
or ``truncated``); :func:`run_episode` is the whole loop over it. A step's phases are methods of their
own (``_sense``, ``_map``, ``_control``, ``_physics``, ``_record``), so a profiler, or a
:class:`PhaseTimer` passed to the episode, sees each of them.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ebapf_sim.controllers import ParamError, controller_class
from ebapf_sim.grid import OccupancyGrid
from ebapf_sim.params import SIM_KEYS, SimParams, sim_params, split_params
from ebapf_sim.physics import Simulation
from ebapf_sim.sensors import RangeSensor, Scan
from ebapf_sim.types import (
    Command,
    Controller,
    ControlTrace,
    Event,
    Observation,
    Recorder,
    StepRecord,
    TaskInfo,
)
from ebapf_sim.world import WorldSpec

__all__ = ["RESULT_FIELDS", "SIM_KEYS", "Episode", "EpisodeResult", "PhaseTimer", "SimParams", "StepResult",
           "run_episode", "split_params"]

RESULT_FIELDS = ("world", "controller", "seed", "reached_goal", "outcome", "steps", "max_steps", "sim_time_s",
                 "path_length_m", "optimal_length_m", "collisions", "min_clearance_m", "equilibria",
                 "sources_injected", "wall_time_s")

PHASES = ("sensing", "mapping", "control", "physics", "record")


@dataclass(slots=True, kw_only=True)
class EpisodeResult:
    """The outcome of one episode (``as_dict`` gives the documented result object).

    ``outcome`` is ``reached_goal`` or ``stalled`` (terminated: the task ended), ``timeout`` (truncated
    at ``max_steps``), ``interrupted``, or ``running`` while the episode is still going.
    ``optimal_length_m`` is left ``None`` by the loop; callers that want the reference fill it in
    (:func:`ebapf_sim.optimal.optimal_length`).
    """

    world: str
    controller: str
    seed: int
    reached_goal: bool
    outcome: str
    steps: int
    max_steps: int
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


@dataclass(slots=True)
class StepResult:
    """What one :meth:`Episode.step` did.

    ``observation`` is what the controller sees next (once the episode is over: the final state);
    ``terminated``: the task ended (goal reached, or the controller gave up); ``truncated``: the step
    budget ran out; ``events`` happened during this step (including the final one).
    """

    observation: Observation | None
    terminated: bool
    truncated: bool
    events: tuple[Event, ...]
    command: Command
    trace: ControlTrace | None


class PhaseTimer:
    """Accumulates wall time per phase of the step (``seconds[phase]``); pass one as ``Episode(timer=...)``."""

    def __init__(self) -> None:
        self.seconds = dict.fromkeys(PHASES, 0.0)

    def add(self, phase: str, seconds: float) -> None:
        self.seconds[phase] += seconds


class Episode:
    """One episode of a controller in a world, stepped by the caller.

    Args:
        world: the scenario.
        controller: a registered controller name, or a Controller instance (then ``params`` only sets
            :class:`SimParams` keys).
        params: ``--set``-style overrides (strings or values) for the simulation and the controller,
            on top of the world's ``[controller]`` table.
        seed: seeds one ``SeedSequence``; its children drive sensor noise and the controller.
        recorder: a sink called every step (``None``: nothing is recorded, and no step record is built).
        max_steps: overrides ``SimParams.max_steps``.
        timer: a :class:`PhaseTimer` to charge each phase's wall time to (``None``: not timed).

    Every parameter is checked here, before anything runs: a bad one raises :class:`ParamError`
    (including those that depend on the robot, such as ``dt_s``/``substeps`` or EB-APF's source range).
    Same world, controller, parameters and seed give the same trajectory, bit for bit.
    """

    def __init__(self, world: WorldSpec, controller: str | Controller = "ebapf", *,
                 params: Mapping[str, Any] | None = None, seed: int = 0, recorder: Recorder | None = None,
                 max_steps: int | None = None, timer: PhaseTimer | None = None):
        if isinstance(controller, str):
            sim_p, ctrl_p = split_params(controller, params, world)
            self.controller: Controller = controller_class(controller)(ctrl_p)
        else:
            sim_p = sim_params(params)
            self.controller = controller
        if max_steps is not None:
            if int(max_steps) < 1:
                raise ParamError("max_steps: must be an integer >= 1")
            sim_p = dataclasses.replace(sim_p, max_steps=int(max_steps))
        self.world = world
        self.sim_params = sim_p.resolved(world)
        self.recorder = recorder
        self.timer = timer
        self.seed = seed
        robot = world.robot
        self.task = TaskInfo(goal=np.array(world.goal.position, dtype=float), goal_tolerance_m=world.goal.tolerance_m,
                             robot_radius_m=robot.radius_m, robot_mass_kg=robot.mass_kg,
                             max_speed_mps=robot.max_speed_mps, max_force_n=robot.max_force_n,
                             dt_s=self.sim_params.dt_s, bounds=world.bounds,
                             sensor_range_m=world.sensor.range_m)
        self._sensor = RangeSensor(rays=world.sensor.rays, range_m=world.sensor.range_m, fov_deg=world.sensor.fov_deg,
                                   noise_std_m=world.sensor.noise_std_m, edges=world.edges(), bounds=world.bounds)
        self._check()
        self._started = False
        self._closed = False

    def _check(self) -> None:
        """Raise :class:`ParamError` now for parameters that only the robot and the task can judge."""
        try:
            Simulation.check_step(self.world, dt=self.sim_params.dt_s, substeps=self.sim_params.substeps)
            self.controller.reset(rng=np.random.default_rng(0), task=self.task)
        except ParamError:
            raise
        except ValueError as exc:
            raise ParamError(str(exc)) from None

    # -- lifecycle ---------------------------------------------------------------------------------
    def reset(self, seed: int | None = None) -> Observation:
        """Start (or restart) the episode; return the first observation.

        ``seed`` replaces the episode's seed; ``None`` keeps the one given at construction.
        """
        if self._started and not self._closed:
            self.close()
        if seed is not None:
            self.seed = int(seed)
        sp = self.sim_params
        sensor_ss, ctrl_ss = np.random.SeedSequence(self.seed).spawn(2)
        self._noise_rng = np.random.default_rng(sensor_ss)
        self.sim = Simulation(self.world, dt=sp.dt_s, substeps=sp.substeps)
        self.grid = OccupancyGrid(self.world.bounds, sp.cell_m)
        self.controller.reset(rng=np.random.default_rng(ctrl_ss), task=self.task)
        self.params = {**dataclasses.asdict(sp), **_params_of(self.controller)}
        self._recording = self.recorder is not None
        if self._recording:
            self.recorder.begin(self.world, {"controller": self.controller.name, "seed": self.seed,
                                             "params": self.params})
        self._heading = math.radians(self.world.robot.heading_deg)
        self._turns_with_motion = self.world.sensor.fov_deg < 360.0  # a 360-degree sensor's beams stay fixed
        self.steps = 0
        self.path_length_m = 0.0
        self.min_clearance_m = math.inf
        self.outcome = "running"
        self.events: list[Event] = []
        self._contacts_seen = 0
        self._traj = np.empty((sp.max_steps + 1, 2))
        self._t0 = time.perf_counter()
        self._wall = 0.0
        self._started, self._closed = True, False
        self._observe(self.sim.position)
        return self.obs

    def step(self, command: Command | np.ndarray | None = None) -> StepResult:
        """Advance one control step.

        With ``command`` ``None`` the episode's controller acts on the current observation; otherwise
        ``command`` (a :class:`Command` or a force array, N, world frame) is applied instead and the
        controller is not called (the caller is the controller; a recording then shows that force as
        the total, with no field components).
        """
        if not self._started or self.outcome != "running":
            raise RuntimeError("step() on an episode that is not running: call reset() first")
        obs = self.obs
        step = self.steps
        if command is None:
            cmd, trace = self._control(obs)
        else:
            cmd = command if isinstance(command, Command) else Command(force=np.asarray(command, dtype=float))
            trace = None
        pos = obs.position
        at = (float(pos[0]), float(pos[1]))
        events: list[Event] = [] if trace is None else list(trace.events)
        if cmd.give_up:
            events.append(Event("gave_up", step, at, f"{self.controller.name} gave up at an equilibrium"))
        self._physics(cmd.force)
        if self.sim.contacts != self._contacts_seen:
            self._contacts_seen = self.sim.contacts
            events.append(Event("contact", step, at, f"contact #{self._contacts_seen} with an obstacle"))
        if self._recording:
            self._record(obs, cmd, trace, events)
        new_pos = self.sim.position
        self.path_length_m += math.hypot(new_pos[0] - pos[0], new_pos[1] - pos[1])
        self.steps = step = step + 1
        self._traj[step] = new_pos
        if cmd.give_up:
            self.outcome = "stalled"
        self._observe(new_pos)
        events.extend(self._final_events)
        self.events.extend(events)
        done = self.outcome != "running"
        if done:
            self.close()
        return StepResult(observation=self.obs, terminated=self.outcome in ("reached_goal", "stalled"),
                          truncated=self.outcome == "timeout", events=tuple(events), command=cmd, trace=trace)

    def close(self, outcome: str | None = None) -> None:
        """End the episode (idempotent): fix the outcome (``interrupted`` if it was still running) and
        finalise the recording."""
        if self._closed or not self._started:
            return
        if outcome is not None or self.outcome == "running":
            self.outcome = outcome or "interrupted"
        self._wall = time.perf_counter() - self._t0
        self._closed = True
        if self._recording:
            self.recorder.end(self.result().as_dict(), self._final_events if self.outcome != "interrupted" else ())

    def result(self) -> EpisodeResult:
        """The episode's result so far (final once it has terminated, been truncated or closed)."""
        c = self.controller.counters()
        wall = self._wall if self._closed else time.perf_counter() - self._t0
        return EpisodeResult(
            world=self.world.name, controller=self.controller.name, seed=self.seed,
            reached_goal=self.outcome == "reached_goal", outcome=self.outcome, steps=self.steps,
            max_steps=self.sim_params.max_steps, sim_time_s=round(self.steps * self.sim_params.dt_s, 9),
            path_length_m=self.path_length_m, optimal_length_m=None, collisions=self.sim.contacts,
            min_clearance_m=self.min_clearance_m, equilibria=int(c.get("equilibria", 0)),
            sources_injected=int(c.get("sources_injected", 0)), wall_time_s=wall,
            trajectory=self._traj[: self.steps + 1].copy(), events=list(self.events), params=dict(self.params))

    @property
    def heading_rad(self) -> float:
        """The sensor's heading (rad, world frame): fixed for a 360-degree sensor, else along the motion."""
        return self._heading

    # -- the phases --------------------------------------------------------------------------------
    def _observe(self, pos: np.ndarray) -> None:
        """Check the end of the episode at ``pos``, then sense and map: the next observation."""
        self._final_events: list[Event] = []
        step = self.steps
        vel = self.sim.velocity
        self._clear = self._timed("physics", self.sim.clearance)
        self.min_clearance_m = min(self.min_clearance_m, self._clear)
        goal = self.task.goal
        self._dist = math.hypot(pos[0] - goal[0], pos[1] - goal[1])
        at = (float(pos[0]), float(pos[1]))
        if self.outcome == "running":
            if self._dist <= self.task.goal_tolerance_m:
                self.outcome = "reached_goal"
                self._final_events.append(Event("goal_reached", step, at, f"goal reached after {step} steps"))
            elif step >= self.sim_params.max_steps:
                self.outcome = "timeout"
                self._final_events.append(Event("timeout", step, at,
                                                f"gave up: max_steps = {self.sim_params.max_steps} reached"))
        if step == 0:
            self._traj[0] = pos
        speed = math.hypot(vel[0], vel[1])
        if self._turns_with_motion and speed > 0.05:  # the sensor looks where the robot goes
            self._heading = math.atan2(vel[1], vel[0])
        scan = self._sense(pos)
        new_cells = self._map(scan)
        self.obs = Observation(step=step, time_s=step * self.sim_params.dt_s, position=pos, velocity=vel, scan=scan,
                               grid=self.grid, new_cells=new_cells)

    def _timed(self, phase: str, fn: Callable[..., Any], *args: Any) -> Any:
        """``fn(*args)``, its wall time charged to ``phase`` when the episode has a timer."""
        if self.timer is None:
            return fn(*args)
        t0 = time.perf_counter()
        out = fn(*args)
        self.timer.add(phase, time.perf_counter() - t0)
        return out

    def _sense(self, pos: np.ndarray) -> Scan:
        return self._timed("sensing", self._sensor.scan, pos, self._heading, self._noise_rng)

    def _map(self, scan: Scan) -> int:
        return self._timed("mapping", self.grid.integrate, scan)

    def _control(self, obs: Observation) -> tuple[Command, ControlTrace]:
        return self._timed("control", self.controller.act, obs)

    def _physics(self, force: np.ndarray) -> None:
        self._timed("physics", self.sim.step, force)

    def _record(self, obs: Observation, cmd: Command, trace: ControlTrace | None, events: list[Event]) -> None:
        self._timed("record", self._log_step, obs, cmd, trace, events)

    def _log_step(self, obs: Observation, cmd: Command, trace: ControlTrace | None, events: list[Event]) -> None:
        rec = self.recorder
        grid_changed = obs.new_cells > 0
        if trace is None:  # the caller's own force: no field of ours explains it
            zero = np.zeros(2)
            trace = ControlTrace(f_att=zero, f_rep=zero, f_src=zero, f_total=np.asarray(cmd.force, dtype=float),
                                 clearance_m=math.nan)
            fimg = None
        else:
            wants = rec.wants_field(obs.step, grid_changed, trace.sources_changed)
            fimg = self.controller.field_image(obs) if wants else None
        if len(events) != len(trace.events):  # the loop's own events (contact, gave up) join the controller's
            trace = dataclasses.replace(trace, events=tuple(events))
        rec.log_step(StepRecord(step=obs.step, time_s=obs.time_s, position=obs.position, velocity=obs.velocity,
                                scan=obs.scan, command=cmd, trace=trace,
                                distance_to_goal_m=self._dist, true_clearance_m=self._clear,
                                contacts=self.sim.contacts, grid=self.grid, grid_changed=grid_changed, field=fimg))


def run_episode(world: WorldSpec, controller: str | Controller = "ebapf", *, seed: int = 0,
                params: Mapping[str, Any] | None = None, max_steps: int | None = None,
                recorder: Recorder | None = None, on_step: Callable[[int], None] | None = None,
                compute_optimal: bool = False, timer: PhaseTimer | None = None) -> EpisodeResult:
    """Run one whole episode of ``controller`` in ``world`` (arguments as for :class:`Episode`).

    ``on_step`` is called with the step count after every step (progress bars); with
    ``compute_optimal`` the result's ``optimal_length_m`` is filled in after the episode.
    An interrupt (Ctrl-C) closes the episode as ``interrupted`` (the recording keeps the steps so far)
    and propagates.
    """
    ep = Episode(world, controller, params=params, seed=seed, recorder=recorder, max_steps=max_steps, timer=timer)
    ep.reset()
    try:
        done = False
        while not done:
            out = ep.step()
            done = out.terminated or out.truncated
            if on_step is not None:
                on_step(ep.steps)
    finally:
        ep.close()
    result = ep.result()
    if compute_optimal:
        from ebapf_sim.optimal import optimal_length

        result.optimal_length_m = optimal_length(world)
    return result


def _params_of(ctrl: Controller) -> dict[str, Any]:
    """The controller's parameters as a dict (empty when they are not a dataclass)."""
    return dataclasses.asdict(ctrl.params) if dataclasses.is_dataclass(ctrl.params) else {}
