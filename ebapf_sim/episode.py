"""The episode: sense -> map -> control -> physics -> record, one step at a time.

:class:`Episode` is the stepping API (Gymnasium-shaped: ``reset`` then ``step`` until ``terminated``
or ``truncated``); :func:`run_episode` is the whole loop over it. A step's phases are methods of their
own (``_sense``, ``_map``, ``_control``, ``_physics``, ``_record``), so a profiler, or a
:class:`PhaseTimer` passed to the episode, sees each of them.

A world with several robots (``[[robots]]``) runs them all in one episode: each robot has its own
sensor, map, controller and tallies (an :class:`_Agent`); every step, each running robot is
controlled, then one physics step moves them all, then each senses and maps the new instant. A robot
that has finished (goal reached, or its controller gave up) brakes to a stop and stays in the world as
an obstacle for the others; the episode ends when every robot has finished or the budget runs out.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ebapf_sim.controllers import ParamError, controller_class, controller_names
from ebapf_sim.geometry import xy
from ebapf_sim.grid import OccupancyGrid
from ebapf_sim.limits import LIMITS
from ebapf_sim.params import SIM_KEYS, SimParams, fleet_params, sim_params, split_params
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
from ebapf_sim.world.spec import AgentSpec

__all__ = ["RESULT_FIELDS", "SIM_KEYS", "Episode", "EpisodeResult", "PhaseTimer", "SimParams", "StepResult",
           "check_params", "run_episode", "split_params"]

RESULT_FIELDS = ("world", "controller", "seed", "robot", "reached_goal", "outcome", "steps", "max_steps",
                 "sim_time_s", "path_length_m", "optimal_length_m", "collisions", "contacts_static",
                 "contacts_mover", "contacts_robot", "min_clearance_m", "equilibria", "sources_injected",
                 "wall_time_s")

PHASES = ("sensing", "mapping", "control", "physics", "record")
_NO_POINTS = np.empty((0, 2))


@dataclass(slots=True, kw_only=True)
class EpisodeResult:
    """The outcome of one episode (``as_dict`` gives the documented result object).

    ``outcome`` is ``reached_goal`` or ``stalled`` (terminated: the task ended), ``timeout`` (truncated
    at ``max_steps``), ``interrupted``, or ``running`` while the episode is still going.
    ``optimal_length_m`` is left ``None`` by the loop; callers that want the reference fill it in
    (:func:`ebapf_sim.optimal.optimal_length`). ``collisions`` is the sum of the contacts by kind
    (``contacts_static``: walls and obstacles, ``contacts_mover``, ``contacts_robot``: other robots).

    In a ``[[robots]]`` world the episode's result is the whole scene's: ``robots`` lists one result per
    robot (``robot`` = its index; ``steps`` = the step it finished at), and the scene's own fields are
    totals (contacts, path length, equilibria, sources), the smallest clearance, ``reached_goal`` =
    every robot reached its goal, ``outcome`` = ``reached_goal`` if all did, else ``timeout`` if any robot
    was still running at the budget, else ``stalled``; its ``robot`` is ``None`` and its
    ``trajectory`` robot 0's.
    """

    world: str
    controller: str
    seed: int
    robot: int | None
    reached_goal: bool
    outcome: str
    steps: int
    max_steps: int
    sim_time_s: float
    path_length_m: float
    optimal_length_m: float | None
    collisions: int
    contacts_static: int
    contacts_mover: int
    contacts_robot: int
    min_clearance_m: float
    equilibria: int
    sources_injected: int
    wall_time_s: float
    trajectory: np.ndarray = field(repr=False)
    events: list[Event] = field(repr=False, default_factory=list)
    params: dict[str, Any] = field(repr=False, default_factory=dict)
    robots: list[EpisodeResult] | None = field(repr=False, default=None)

    def as_dict(self) -> dict[str, Any]:
        """The result object: :data:`RESULT_FIELDS`; a scene's adds ``robots`` (and has no ``robot``)."""
        if self.robots is None:
            return {k: getattr(self, k) for k in RESULT_FIELDS}
        out = {k: getattr(self, k) for k in RESULT_FIELDS if k != "robot"}
        out["robots"] = [r.as_dict() for r in self.robots]
        return out

    def rows(self) -> list[EpisodeResult]:
        """One result per robot (a one-robot episode: itself)."""
        return [self] if self.robots is None else list(self.robots)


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


def _integer_arg(name: str, value: Any, lo: int, hi: int | None = None) -> int:
    """``value`` as an int when it is an integer (numpy's too, not a bool) in ``[lo, hi]``; else :class:`ParamError`."""
    integer = isinstance(value, int | np.integer) and not isinstance(value, bool)
    if not integer or value < lo or (hi is not None and value > hi):
        rule = f">= {lo}" if hi is None else f"in [{lo}, {hi:,}]"
        raise ParamError(f"{name}: must be an integer {rule} (got {value!r})")
    return int(value)


def check_max_steps(max_steps: Any) -> int:
    """A step budget given as an argument (``max_steps=``): an integer in the range of the ``max_steps``
    parameter, 0 (automatic) excluded (:class:`ParamError` otherwise)."""
    return _integer_arg("max_steps", max_steps, 1, int(LIMITS["max_steps"].hi))


def _check_seed(seed: Any) -> int:
    """An episode seed: an integer >= 0 (:class:`ParamError` otherwise)."""
    return _integer_arg("seed", seed, 0)


class _Agent:
    """One robot's share of an episode: its controller, task, sensor, map and tallies."""

    def __init__(self, index: int, spec: AgentSpec, controller: Controller, task: TaskInfo, sensor: RangeSensor):
        self.index = index
        self.spec = spec
        self.controller = controller
        self.task = task
        self.sensor = sensor
        self.goal_xy = xy(task.goal)
        self.xy = (math.nan, math.nan)  # the position of the current observation, as floats

    def reset(self, sp: SimParams, heading_deg: float) -> None:
        self.outcome = "running"
        self.steps = 0
        self.path_length_m = 0.0
        self.min_clearance_m = math.inf
        self.events: list[Event] = []
        self.contacts_seen = 0
        self.traj = np.empty((sp.max_steps + 1, 2))
        self.heading = math.radians(heading_deg)
        self.final_events: list[Event] = []
        self.params: dict[str, Any] = {}


class Episode:
    """One episode of a controller in a world, stepped by the caller.

    Args:
        world: the scenario.
        controller: a registered controller name, or a Controller instance (then ``params`` may only set
            :class:`SimParams` keys, and of the world's ``[controller]`` table only those apply). In a
            ``[[robots]]`` world, the controller of every robot that does not name its own (an instance only
            for a world of one robot).
        params: ``--set``-style overrides (strings or values) for the simulation and the controller,
            on top of the world's ``[controller]`` table (in a fleet of several controllers, each key
            goes to the controllers that have it).
        seed: seeds one ``SeedSequence``; its children drive sensor noise and the controller (robot
            ``k`` takes children ``2k`` and ``2k + 1``).
        recorder: a sink called every step (``None``: nothing is recorded, and no step record is built).
            In a ``[[robots]]`` world, ``recorder.robot(k)`` is robot ``k``'s sink.
        max_steps: overrides ``SimParams.max_steps``.
        timer: a :class:`PhaseTimer` to charge each phase's wall time to (``None``: not timed).

    Every parameter is checked here, before anything runs: a bad one raises :class:`ParamError`
    (including those that depend on the robot, such as ``dt_s``/``substeps`` or EB-APF's source range).
    Same world, controller, parameters and seed give the same trajectory, bit for bit.
    """

    def __init__(self, world: WorldSpec, controller: str | Controller = "ebapf", *,
                 params: Mapping[str, Any] | None = None, seed: int = 0, recorder: Recorder | None = None,
                 max_steps: int | None = None, timer: PhaseTimer | None = None):
        specs = world.agents
        if isinstance(controller, str):
            names = [a.controller or controller for a in specs]
            if len(specs) == 1:
                sim_p, ctrl_p = split_params(names[0], params, world)
                ctrl_ps = [ctrl_p]
            else:
                sim_p, ctrl_ps = fleet_params(names, params, world)
            controllers: list[Controller] = [controller_class(n)(p) for n, p in zip(names, ctrl_ps, strict=True)]
        else:
            if len(specs) != 1:
                raise ParamError(f"{world.source}: a controller instance, and the Gymnasium env, drive one robot; "
                                 f"this world has {len(specs)} ([[robots]]): run it by controller name (Episode, "
                                 f"run_episode, ebapf run)")
            sim_p = sim_params(params, world)
            controllers = [controller]
        if max_steps is not None:
            sim_p = dataclasses.replace(sim_p, max_steps=check_max_steps(max_steps))
        self.world = world
        self.sim_params = sim_p.resolved(world)
        self.recorder = recorder
        self.timer = timer
        self.seed = _check_seed(seed)
        sensor = None
        self.agents: list[_Agent] = []
        for k, (spec, ctrl) in enumerate(zip(specs, controllers, strict=True)):
            robot = spec.robot
            task = TaskInfo(goal=np.array(spec.goal.position, dtype=float), goal_tolerance_m=spec.goal.tolerance_m,
                            robot_radius_m=robot.radius_m, robot_mass_kg=robot.mass_kg,
                            max_speed_mps=robot.max_speed_mps, max_force_n=robot.max_force_n,
                            dt_s=self.sim_params.dt_s, bounds=world.bounds, sensor_range_m=world.sensor.range_m)
            if sensor is None:
                sensor = RangeSensor(rays=world.sensor.rays, range_m=world.sensor.range_m,
                                     fov_deg=world.sensor.fov_deg, noise_std_m=world.sensor.noise_std_m,
                                     edges=world.edges(), bounds=world.bounds)
            else:  # the robots share the static edge index
                sensor = sensor.clone()
            self.agents.append(_Agent(k, spec, ctrl, task, sensor))
        self.controller: Controller = self.agents[0].controller
        self.task = self.agents[0].task
        self._sensor = self.agents[0].sensor
        self._check()
        self._started = False
        self._closed = False

    def _check(self) -> None:
        """Raise :class:`ParamError` now for parameters that only the robot and the task can judge."""
        try:
            Simulation.check_step(self.world, dt=self.sim_params.dt_s, substeps=self.sim_params.substeps)
            for agent in self.agents:
                agent.controller.reset(rng=np.random.default_rng(0), task=agent.task)
        except ParamError:
            raise
        except ValueError as exc:
            raise ParamError(str(exc)) from None

    # -- lifecycle ---------------------------------------------------------------------------------
    def reset(self, seed: int | None = None) -> Observation:
        """Start (or restart) the episode; return the first observation (robot 0's).

        ``seed`` replaces the episode's seed, for this reset and the next ones; ``None`` keeps the current
        one (the constructor's until a reset gives another). The same seed gives the same episode.
        """
        if self._started and not self._closed:
            self.close()
        if seed is not None:
            self.seed = _check_seed(seed)
        sp = self.sim_params
        children = np.random.SeedSequence(self.seed).spawn(2 * len(self.agents))
        self.sim = Simulation(self.world, dt=sp.dt_s, substeps=sp.substeps)
        self._dynamic = self.world.dynamic
        self._fleet = self.world.multi_robot
        self._controllers_act = [None] * len(self.agents)  # step() without a command: every controller acts
        self._radii = np.array([a.spec.robot.radius_m for a in self.agents])
        forget = sp.forgets(self.world)
        self._turns_with_motion = self.world.sensor.fov_deg < 360.0  # a 360-degree sensor's beams stay fixed
        for agent in self.agents:
            agent.noise_rng = np.random.default_rng(children[2 * agent.index])
            agent.grid = OccupancyGrid(self.world.bounds, sp.cell_m, forget=forget)
            agent.controller.reset(rng=np.random.default_rng(children[2 * agent.index + 1]), task=agent.task)
            agent.reset(sp, agent.spec.robot.heading_deg)
            agent.params = {**dataclasses.asdict(sp), **_params_of(agent.controller)}
        self.params = self.agents[0].params
        self._recording = self.recorder is not None
        if self._recording:
            meta = {"controller": self._controller_label(), "seed": self.seed, "params": self.params,
                    "forget": forget}
            if self.world.multi_robot:
                meta["robots"] = [{"controller": a.controller.name, "params": a.params} for a in self.agents]
            self.recorder.begin(self.world, meta)
            self._sinks = ([self.recorder.robot(a.index) for a in self.agents] if self.world.multi_robot
                           else [self.recorder])
        self.steps = 0
        self.outcome = "running"
        self.events: list[Event] = []
        self._t0 = time.perf_counter()
        self._wall = 0.0
        self._started, self._closed = True, False
        self._observe_all()
        return self.obs

    # single-robot views (robot 0)
    @property
    def obs(self) -> Observation:
        return self.agents[0].obs

    @property
    def grid(self) -> OccupancyGrid:
        return self.agents[0].grid

    @property
    def observations(self) -> list[Observation]:
        """Every robot's current observation."""
        return [a.obs for a in self.agents]

    def step(self, command: Command | np.ndarray | None = None) -> StepResult:
        """Advance one control step.

        With ``command`` ``None`` the episode's controllers act on the current observations; otherwise
        ``command`` (a :class:`Command` or a force array, N, world frame; for several robots an
        ``(n, 2)`` array or a list of Commands, ``None`` entries left to their controllers) is applied
        instead and the controller is not called (the caller is the controller; a recording then shows
        that force as the total, with no field components). Robots that have finished brake.
        """
        if not self._started or self.outcome != "running":
            raise RuntimeError("step() on an episode that is not running: call reset() first")
        step = self.steps
        given = self._controllers_act if command is None else self._split_command(command)
        forces: list[np.ndarray] = []  # every robot's, in order
        moves = []  # the robots still running: (agent, observation, command, trace, events)
        for agent, cmd in zip(self.agents, given, strict=True):
            if agent.outcome != "running":
                forces.append(self._brake(agent))
                continue
            obs = agent.obs
            trace = None
            if cmd is None:
                cmd, trace = self._control(agent, obs)
            events: list[Event] = [] if trace is None else list(trace.events)
            if cmd.give_up:
                events.append(Event("gave_up", step, xy(obs.position),
                                    f"{agent.controller.name} gave up at an equilibrium"))
            forces.append(cmd.force)
            moves.append((agent, obs, cmd, trace, events))
        self._physics(forces[0] if len(forces) == 1 else np.array([np.reshape(f, 2) for f in forces], dtype=float))
        sim = self.sim
        positions = [sim.robot_position(a.index) for a in self.agents]  # the new instant, read once
        out_events: list[Event] = []
        for agent, obs, cmd, trace, events in moves:
            total = sim.robot_contacts(agent.index)
            if total != agent.contacts_seen:
                agent.contacts_seen = total
                closing = sim.closing.pop(agent.index, None)
                detail = f"contact #{total} with {self._touched(agent)}"
                data: tuple = ()
                if closing is not None:
                    detail += f" (closing in: the robot at {closing[0]:.2f} m/s, the other at {closing[1]:.2f} m/s)"
                    data = (("robot_closing_mps", closing[0]), ("other_closing_mps", closing[1]))
                events.append(Event("contact", step, xy(obs.position), detail, data))
            if self._recording:
                self._record(agent, obs, cmd, trace, events)
            new_pos = positions[agent.index]
            x, y = new_pos.tolist()
            agent.path_length_m += math.hypot(x - agent.xy[0], y - agent.xy[1])
            agent.steps = step + 1
            agent.traj[step + 1] = new_pos
            if cmd.give_up:
                agent.outcome = "stalled"
            agent.events.extend(events)
            out_events.extend(events)
        self.steps = step + 1
        self._observe_all([m[0] for m in moves], positions)
        for agent, *_ in moves:
            if agent.final_events:
                agent.events.extend(agent.final_events)
                out_events.extend(agent.final_events)
        self.events.extend(out_events)
        self._settle()
        done = self.outcome != "running"
        first = moves[0] if moves and moves[0][0].index == 0 else None  # robot 0's move, if it moved
        if done:
            self.close()
        return StepResult(observation=self.obs, terminated=self.outcome in ("reached_goal", "stalled"),
                          truncated=self.outcome == "timeout", events=tuple(out_events),
                          command=Command(force=forces[0]) if first is None else first[2],
                          trace=None if first is None else first[3])

    def _split_command(self, command: Command | np.ndarray | list | None) -> list[Command | None]:
        n = len(self.agents)
        if command is None:
            return [None] * n
        if isinstance(command, Command):
            items: list = [command]
        elif isinstance(command, list | tuple) and any(c is None or isinstance(c, Command) for c in command):
            items = list(command)  # Commands (or None) per robot
        else:  # one force, or one per robot
            forces = np.asarray(command, dtype=float)
            if n > 1 and forces.shape != (n, 2):
                raise ValueError(f"command: expected {n} forces, an array of shape ({n}, 2), got one of shape "
                                 f"{forces.shape}")
            items = list(forces.reshape(-1, 2)) if forces.size and forces.shape[-1:] == (2,) else [forces]
        if len(items) != n:
            raise ValueError(f"command: expected {n} force(s), got {len(items)}")
        out = [c if c is None or isinstance(c, Command) else Command(force=np.asarray(c, dtype=float)) for c in items]
        for c in out:
            if c is not None and np.shape(c.force) != (2,):
                raise ValueError(f"command: a force is (fx, fy) in N, got an array of shape {np.shape(c.force)}")
        return out

    def _brake(self, agent: _Agent) -> np.ndarray:
        """The force that stops a finished robot within a step (clipped to its ``max_force`` by physics)."""
        return -agent.spec.robot.mass_kg * self.sim.robot_velocity(agent.index) / self.sim_params.dt_s

    def _touched(self, agent: _Agent) -> str:
        kinds = self.sim.touching_kinds(agent.index)
        names = {"static": "an obstacle", "mover": "a mover", "robot": "another robot"}
        return " and ".join(names[k] for k in kinds) or "an obstacle"

    def _settle(self) -> None:
        """The episode's outcome from its robots': running while any robot runs."""
        outcomes = [a.outcome for a in self.agents]
        if "running" in outcomes:  # the common case
            return
        if all(o == "reached_goal" for o in outcomes):
            self.outcome = "reached_goal"
        elif "timeout" in outcomes:
            self.outcome = "timeout"
        else:
            self.outcome = "stalled"

    def close(self, outcome: str | None = None) -> None:
        """End the episode (idempotent): fix the outcome (``interrupted`` if it was still running) and
        finalise the recording."""
        if self._closed or not self._started:
            return
        if outcome is not None or self.outcome == "running":
            self.outcome = outcome or "interrupted"
            for agent in self.agents:
                if agent.outcome == "running":
                    agent.outcome = self.outcome
        self._wall = time.perf_counter() - self._t0
        self._closed = True
        if self._recording:
            final = [] if self.outcome == "interrupted" else [e for a in self.agents for e in a.final_events]
            self.recorder.end(self.result().as_dict(), final)

    def result(self) -> EpisodeResult:
        """The episode's result so far (final once it has terminated, been truncated or closed)."""
        if not self._started:
            raise RuntimeError("result() before reset(): the episode has not started")
        wall = self._wall if self._closed else time.perf_counter() - self._t0
        rows = [self._agent_result(a, wall) for a in self.agents]
        if not self.world.multi_robot:
            return rows[0]
        kinds = {k: sum(getattr(r, k) for r in rows) for k in ("collisions", "contacts_static", "contacts_mover",
                                                               "contacts_robot", "equilibria", "sources_injected")}
        return EpisodeResult(
            world=self.world.name, controller=self._controller_label(), seed=self.seed, robot=None,
            reached_goal=self.outcome == "reached_goal", outcome=self.outcome, steps=self.steps,
            max_steps=self.sim_params.max_steps, sim_time_s=round(self.steps * self.sim_params.dt_s, 9),
            path_length_m=sum(r.path_length_m for r in rows), optimal_length_m=None,
            min_clearance_m=min(r.min_clearance_m for r in rows), wall_time_s=wall, **kinds,
            trajectory=rows[0].trajectory, events=list(self.events), params=dict(self.params), robots=rows)

    def _agent_result(self, agent: _Agent, wall: float) -> EpisodeResult:
        c = agent.controller.counters()
        by_kind = self.sim.contacts_by_kind[agent.index]
        outcome = agent.outcome if agent.outcome != "running" else self.outcome
        return EpisodeResult(
            world=self.world.name, controller=agent.controller.name, seed=self.seed, robot=agent.index,
            reached_goal=outcome == "reached_goal", outcome=outcome, steps=agent.steps,
            max_steps=self.sim_params.max_steps, sim_time_s=round(agent.steps * self.sim_params.dt_s, 9),
            path_length_m=agent.path_length_m, optimal_length_m=None, collisions=int(by_kind.sum()),
            contacts_static=int(by_kind[0]), contacts_mover=int(by_kind[1]), contacts_robot=int(by_kind[2]),
            min_clearance_m=agent.min_clearance_m, equilibria=int(c.get("equilibria", 0)),
            sources_injected=int(c.get("sources_injected", 0)), wall_time_s=wall,
            trajectory=agent.traj[: agent.steps + 1].copy(), events=list(agent.events), params=dict(agent.params))

    def _controller_label(self) -> str:
        return "+".join(dict.fromkeys(a.controller.name for a in self.agents))

    @property
    def heading_rad(self) -> float:
        """The sensor's heading (rad, world frame): fixed for a 360-degree sensor, else along the motion."""
        return self.agents[0].heading

    # -- the phases --------------------------------------------------------------------------------
    def _observe_all(self, agents: list[_Agent] | None = None, positions: list[np.ndarray] | None = None) -> None:
        """Check the end of the episode for the robots that moved (all: ``None``), at ``positions`` (every
        robot's, read after physics; ``None``: read now), then let each sense and map."""
        if positions is None:
            positions = [self.sim.robot_position(a.index) for a in self.agents]
        movers = self.sim.mover_positions() if self.world.movers else None
        robots = np.array(positions) if len(self.agents) > 1 else None
        for agent in self.agents if agents is None else agents:
            self._observe(agent, positions[agent.index], movers, robots)

    def _observe(self, agent: _Agent, pos: np.ndarray, movers: np.ndarray | None,
                 robots: np.ndarray | None) -> None:
        """Check the end of ``agent``'s task at ``pos``, then sense and map: its next observation."""
        agent.final_events = []
        step = self.steps
        k = agent.index
        vel = self.sim.robot_velocity(k)
        agent.clear = self._timed("physics", self.sim.clearance, 5.0, k)
        agent.min_clearance_m = min(agent.min_clearance_m, agent.clear)
        agent.xy = x, y = pos.tolist()
        agent.dist = math.hypot(x - agent.goal_xy[0], y - agent.goal_xy[1])
        if agent.outcome == "running":
            who, data = (f"robot {k}: ", (("robot", k),)) if self._fleet else ("", ())
            if agent.dist <= agent.task.goal_tolerance_m:
                agent.outcome = "reached_goal"
                agent.final_events.append(Event("goal_reached", step, xy(pos), f"{who}goal reached after {step} steps",
                                                data))
            elif step >= self.sim_params.max_steps:
                agent.outcome = "timeout"
                agent.final_events.append(Event("timeout", step, xy(pos),
                                                f"{who}gave up: max_steps = {self.sim_params.max_steps} reached", data))
        if step == 0:
            agent.traj[0] = pos
        if self._turns_with_motion and math.hypot(vel[0], vel[1]) > 0.05:  # the sensor looks where the robot goes
            agent.heading = math.atan2(vel[1], vel[0])
        moving = (self.sim.track.shapes(movers if movers is not None else _NO_POINTS, robots, self._radii, k)
                  if self._dynamic else None)
        scan = self._sense(agent, pos, moving)
        new_cells = self._map(agent, scan)
        agent.obs = Observation(step=step, time_s=step * self.sim_params.dt_s, position=pos, velocity=vel, scan=scan,
                                grid=agent.grid, new_cells=new_cells)
        agent.movers = movers

    def _timed(self, phase: str, fn: Callable[..., Any], *args: Any) -> Any:
        """``fn(*args)``, its wall time charged to ``phase`` when the episode has a timer."""
        if self.timer is None:
            return fn(*args)
        t0 = time.perf_counter()
        out = fn(*args)
        self.timer.add(phase, time.perf_counter() - t0)
        return out

    def _sense(self, agent: _Agent, pos: np.ndarray, moving: Any) -> Scan:
        return self._timed("sensing", agent.sensor.scan, pos, agent.heading, agent.noise_rng, moving)

    def _map(self, agent: _Agent, scan: Scan) -> int:
        return self._timed("mapping", agent.grid.integrate, scan)

    def _control(self, agent: _Agent, obs: Observation) -> tuple[Command, ControlTrace]:
        return self._timed("control", agent.controller.act, obs)

    def _physics(self, force: np.ndarray) -> None:
        self._timed("physics", self.sim.step, force)

    def _record(self, agent: _Agent, obs: Observation, cmd: Command, trace: ControlTrace | None,
                events: list[Event]) -> None:
        if self.timer is None:  # (every step of a recorded episode: no timing wrapper when nobody times it)
            self._log_step(agent, obs, cmd, trace, events)
        else:
            self._timed("record", self._log_step, agent, obs, cmd, trace, events)

    def _log_step(self, agent: _Agent, obs: Observation, cmd: Command, trace: ControlTrace | None,
                  events: list[Event]) -> None:
        rec = self._sinks[agent.index]
        grid_changed = obs.new_cells > 0 or agent.grid.removed > 0
        if trace is None:  # the caller's own force: no field of ours explains it
            zero = np.zeros(2)
            trace = ControlTrace(f_att=zero, f_rep=zero, f_src=zero, f_total=np.asarray(cmd.force, dtype=float),
                                 clearance_m=math.nan)
            fimg = None
        else:
            wants = rec.wants_field(obs.step, grid_changed, trace.sources_changed)
            fimg = agent.controller.field_image(obs) if wants else None
        if len(events) != len(trace.events):  # the loop's own events (contact, gave up) join the controller's
            trace = dataclasses.replace(trace, events=tuple(events))
        # in StepRecord's order, by position (3x cheaper than by name, every step): step, time_s, position,
        # velocity, scan, command, trace, distance_to_goal_m, true_clearance_m, contacts (step() has just counted
        # them), grid, grid_changed, field, movers
        rec.log_step(StepRecord(obs.step, obs.time_s, obs.position, obs.velocity, obs.scan, cmd, trace, agent.dist,
                                agent.clear, agent.contacts_seen, agent.grid, grid_changed, fimg, agent.movers))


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

        for row in result.rows():
            row.optimal_length_m = optimal_length(world.solo(row.robot or 0))
    return result


def check_params(world: WorldSpec, controller: str, params: Mapping[str, Any] | None) -> None:
    """Raise :class:`ParamError` if ``params`` are not valid for ``controller`` in ``world`` (every
    robot's controller in a ``[[robots]]`` world); nothing is built or run."""
    names = [a.controller or controller for a in world.agents]
    if len(names) == 1:
        split_params(names[0], params, world)
    else:
        fleet_params(names, params, world)


def check_world_params(world: WorldSpec) -> None:
    """Raise :class:`ParamError` if the world's own parameters (its ``[controller]`` table, with its robot)
    fail a check that an episode of a registered controller makes before it runs: a value out of its range,
    a key no controller has, a step too long for the robot. Each key is judged by the controllers that have it;
    the message names the world file."""
    for name in controller_names():
        try:
            Episode(world, name)
        except ParamError as exc:
            text = str(exc)
            raise ParamError(text if text.startswith(str(world.source)) else f"{world.source}: {text}") from None


def _params_of(ctrl: Controller) -> dict[str, Any]:
    """The controller's parameters as a dict (empty when they are not a dataclass)."""
    return dataclasses.asdict(ctrl.params) if dataclasses.is_dataclass(ctrl.params) else {}
