"""``NavEnv``: one ebapf_sim episode as a Gymnasium environment whose action is the force on the robot.

The definitions (observation, action, reward, end of episode, seeding) are in the package docstring,
:mod:`ebapf_sim.gym`.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ebapf_sim.catalog import find_world
from ebapf_sim.controllers import ParamError
from ebapf_sim.controllers.registry import canonical_name, canonical_params, param_hint
from ebapf_sim.episode import Episode, check_max_steps
from ebapf_sim.gym.raster import Raster
from ebapf_sim.params import SIM_KEYS
from ebapf_sim.types import Command, Controller, ControlTrace, FieldImage, Observation, TaskInfo
from ebapf_sim.validate import did_you_mean, require_nonnegative
from ebapf_sim.world import WorldError, WorldSpec, open_world

POLICY_NAME = "policy"
"""The ``controller`` field of a NavEnv episode's result when no controller is attached (:meth:`NavEnv.attach`)."""


@dataclass(frozen=True, slots=True, kw_only=True)
class RewardWeights:
    """The reward's three terms (all >= 0).

    Attributes:
        progress_per_m: reward per metre of decrease of the distance from the robot's centre to the goal.
        contact_penalty: subtracted once per new contact with an obstacle (a contact that begins).
        goal_bonus: added on the step that reaches the goal.
    """

    progress_per_m: float = 1.0
    contact_penalty: float = 1.0
    goal_bonus: float = 10.0

    def __post_init__(self) -> None:
        require_nonnegative(self, ("progress_per_m", "contact_penalty", "goal_bonus"))


def resolve_world(world: str | os.PathLike | WorldSpec) -> WorldSpec:
    """A :class:`WorldSpec` as is; else the world file or grid map named by a path or a world name
    (:func:`ebapf_sim.catalog.find_world`: ``./worlds``, ``$EBAPF_WORLDS``, the checkout's ``worlds/``)."""
    if isinstance(world, WorldSpec):
        return world
    if isinstance(world, str | os.PathLike):
        return open_world(find_world(world))
    raise WorldError(repr(world), "world", "expected a world name, a path or a WorldSpec")


class _CallerSlot:
    """The episode's controller slot in a NavEnv: the caller supplies every force, so it never acts.

    It keeps what the episode hands a controller at reset (the task and the controller's generator),
    for a policy that wants them (:class:`ebapf_sim.gym.ControllerPolicy`), and reports the name and
    counters of the controller attached to it, if any, in the episode's result.
    """

    def __init__(self) -> None:
        self.rng: np.random.Generator | None = None
        self.task: TaskInfo | None = None
        self.attached: Controller | None = None

    @property
    def name(self) -> str:
        return POLICY_NAME if self.attached is None else self.attached.name

    @property
    def params(self) -> object:
        """The attached controller's parameters (``None``: no parameters of its own)."""
        return None if self.attached is None else self.attached.params

    def reset(self, *, rng: np.random.Generator, task: TaskInfo) -> None:
        self.rng, self.task = rng, task

    def act(self, obs: Observation) -> tuple[Command, ControlTrace]:
        raise RuntimeError("NavEnv steps its episode with the caller's force: its controller slot never acts")

    def field_image(self, obs: Observation) -> FieldImage | None:
        return None

    def counters(self) -> dict[str, int]:
        if self.attached is None:
            return {"equilibria": 0, "sources_injected": 0}
        return self.attached.counters()


def _rotate(v: np.ndarray, angle_rad: float) -> np.ndarray:
    """``v`` rotated by ``angle_rad`` (a copy, exactly ``v`` when the angle is 0)."""
    if angle_rad == 0.0:
        return np.array(v, dtype=float)
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1]])


class NavEnv(gym.Env[dict[str, np.ndarray], np.ndarray]):
    """Navigate a circular robot to the goal of an ebapf_sim world by choosing the force on it.

    Args:
        world: a world name (``paper_wall_gap``, looked up by :func:`ebapf_sim.catalog.find_world`), a path
            to a world file or a grid map (imported with its defaults: :func:`ebapf_sim.world.open_world`),
            or a :class:`WorldSpec` (e.g. from :func:`ebapf_sim.world.import_map` with options).
        params: simulation overrides (``dt_s``, ``substeps``, ``cell_m``, ``max_steps``; strings or values, as
            ``--set``), on top of the world's ``[controller]`` table. Controller parameters belong to the
            policy (``ControllerPolicy(name, params=...)``).
        max_steps: the step budget (``truncated`` when it runs out); default: the automatic budget.
        render_mode: ``None`` or ``"rgb_array"``.
        reward: :class:`RewardWeights`, or a mapping of its fields.

    Attributes:
        episode: the underlying :class:`ebapf_sim.Episode` (``episode.result()`` at any time).
        observation: the episode's current :class:`ebapf_sim.Observation` (with the occupancy grid).
        heading_rad: the robot frame's x axis (world frame, rad): the sensor heading.
        task: what a controller is told at reset (:class:`ebapf_sim.TaskInfo`).
        policy_rng: the generator the episode gives its controller (a child of the episode's seed).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(self, world: str | os.PathLike | WorldSpec, *, params: Mapping[str, Any] | None = None,
                 max_steps: int | None = None, render_mode: str | None = None,
                 reward: RewardWeights | Mapping[str, float] | None = None):
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode: {render_mode!r} is not supported (None or 'rgb_array')")
        if max_steps is not None:
            check_max_steps(max_steps)
        self.world = resolve_world(world)
        if self.world.multi_robot:  # even a fleet of one: its robot's own controller would not drive it
            raise ParamError(f"{self.world.source}: the Gymnasium env drives one robot ([robot]); this world is a "
                             f"[[robots]] world: run it by controller name (Episode, run_episode, ebapf run)")
        self.reward_weights = _reward_weights(reward)
        for key in params or {}:
            if canonical_name(key) not in SIM_KEYS:
                raise ParamError(f"{key}: not a simulation parameter{param_hint(key, SIM_KEYS)} (the env takes "
                                 f"{', '.join(SIM_KEYS)}; controller parameters go to the policy)")
        overrides = canonical_params({k: v for k, v in self.world.controller if canonical_name(k) in SIM_KEYS})
        overrides.update(canonical_params(params))
        self._slot = _CallerSlot()
        self.episode = Episode(self.world, self._slot, params=overrides, max_steps=max_steps)
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": 1.0 / self.episode.sim_params.dt_s}
        sensor, robot = self.world.sensor, self.world.robot
        reach = math.hypot(self.world.width, self.world.height)
        self.observation_space = spaces.Dict({
            "ranges": spaces.Box(0.0, sensor.range_m, (sensor.rays,), np.float32),
            "goal": spaces.Box(-reach, reach, (2,), np.float32),
            "velocity": spaces.Box(-robot.max_speed_mps, robot.max_speed_mps, (2,), np.float32),
        })
        self.action_space = spaces.Box(-robot.max_force_n, robot.max_force_n, (2,), np.float32)
        # the vector observations' bounds, read once (a Dict space's lookup and np.clip cost more than the rest)
        self._bounds = {k: (self.observation_space[k].low, self.observation_space[k].high)
                        for k in ("goal", "velocity")}
        self._goal = np.asarray(self.world.goal.position, dtype=float)
        self._raster: Raster | None = None
        self.resets = 0
        self.observation: Observation | None = None
        self.heading_rad = math.radians(robot.heading_deg)

    @property
    def task(self) -> TaskInfo | None:
        return self._slot.task

    @property
    def policy_rng(self) -> np.random.Generator | None:
        return self._slot.rng

    # -- the Gymnasium API -------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Start an episode. ``seed`` is the episode's seed; ``None`` draws it from the env's generator."""
        super().reset(seed=seed)
        if options:
            raise ValueError(f"options: NavEnv takes no reset options (got {sorted(options)})")
        episode_seed = int(seed) if seed is not None else int(self.np_random.integers(2**32))
        self._slot.attached = None
        obs = self.episode.reset(seed=episode_seed)
        self.resets += 1
        self._enter(obs)
        self._distance_m = self._goal_distance(obs.position)
        self._contacts = 0
        if self._raster is not None:
            self._raster.clear_trail()
        self._mark(obs.position)
        return self._gym_obs(obs), self._info((), None)

    def step(self, action: np.ndarray) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        try:
            a = np.full(1, np.nan) if np.iscomplexobj(action) else np.asarray(action, dtype=float)
        except (TypeError, ValueError):
            a = np.full(1, np.nan)
        if a.shape != (2,) or not (math.isfinite(a[0]) and math.isfinite(a[1])):
            raise ValueError(f"action: expected 2 finite numbers (a force in N, robot frame), got {action!r}")
        ep = self.episode
        out = ep.step(self.to_world_frame(a))
        obs = out.observation
        self._enter(obs)
        distance = self._goal_distance(obs.position)
        contacts = ep.sim.contacts
        w = self.reward_weights
        reward = w.progress_per_m * (self._distance_m - distance) - w.contact_penalty * (contacts - self._contacts)
        if ep.outcome == "reached_goal":
            reward += w.goal_bonus
        self._distance_m, self._contacts = distance, contacts
        self._mark(obs.position)
        done = out.terminated or out.truncated
        info = self._info(out.events, ep.result().as_dict() if done else None)
        return self._gym_obs(obs), float(reward), bool(out.terminated), bool(out.truncated), info

    def render(self) -> np.ndarray | None:
        """An ``rgb_array`` frame (see :mod:`ebapf_sim.gym.raster`), or ``None`` without a render mode."""
        if self.render_mode is None or self.observation is None:
            return None
        movers = self.episode.sim.mover_positions() if self.world.movers else None
        return self._ensure_raster().frame(self.episode.grid, self.observation.position, self.heading_rad, movers)

    def close(self) -> None:
        self.episode.close()

    def attach(self, controller: Controller) -> None:
        """Report ``controller``'s name and counters (equilibria, sources) in this episode's result.

        For a controller that chooses the actions (:class:`ebapf_sim.gym.ControllerPolicy` attaches its own);
        the next :meth:`reset` detaches it (the result's controller is then ``policy``, its counters 0).
        """
        self._slot.attached = controller

    # -- frames ------------------------------------------------------------------------------------
    def to_world_frame(self, v: np.ndarray) -> np.ndarray:
        """A robot-frame vector (an action) in the world frame."""
        return _rotate(v, self.heading_rad)

    def to_robot_frame(self, v: np.ndarray) -> np.ndarray:
        """A world-frame vector (a controller's force) in the robot frame."""
        return _rotate(v, -self.heading_rad)

    # -- helpers -----------------------------------------------------------------------------------
    def _enter(self, obs: Observation) -> None:
        self.observation = obs
        self.heading_rad = self.episode.heading_rad

    def _goal_distance(self, position: np.ndarray) -> float:
        goal = self._goal
        return math.hypot(position[0] - goal[0], position[1] - goal[1])

    def _gym_obs(self, obs: Observation) -> dict[str, np.ndarray]:
        vectors = {"goal": self.to_robot_frame(self._goal - obs.position),
                   "velocity": self.to_robot_frame(obs.velocity)}
        # the sensor keeps ranges in [0, range_m] (and rounding to float32 keeps them there); the vectors
        # are clipped against rounding only (a rotation, the physics' speed clamp): np.clip's arithmetic
        out = {}
        for k, v in vectors.items():
            low, high = self._bounds[k]
            out[k] = np.minimum(np.maximum(v, low), high).astype(np.float32)
        out["ranges"] = obs.scan.ranges.astype(np.float32)
        return out

    def _info(self, events: tuple, result: dict[str, Any] | None) -> dict[str, Any]:
        info = {"step": self.episode.steps, "distance_m": self._distance_m,
                "heading_rad": self.heading_rad, "contacts": self.episode.sim.contacts,
                "events": [e.as_dict() for e in events]}
        if result is not None:
            info["result"] = result
        return info

    def _ensure_raster(self) -> Raster:
        if self._raster is None:
            self._raster = Raster(self.world)
            for p in self.episode.result().trajectory:
                self._raster.mark(p)
        return self._raster

    def _mark(self, position: np.ndarray) -> None:
        if self.render_mode is not None:
            self._ensure_raster().mark(position)


def _reward_weights(reward: RewardWeights | Mapping[str, float] | None) -> RewardWeights:
    if reward is None:
        return RewardWeights()
    if isinstance(reward, RewardWeights):
        return reward
    if not isinstance(reward, Mapping):
        raise ParamError(f"reward: expected a RewardWeights or a mapping of its fields, got {reward!r}")
    names = [f.name for f in dataclasses.fields(RewardWeights)]
    for key in reward:
        if key not in names:
            raise ParamError(f"reward.{key}: unknown reward weight{did_you_mean(key, names)} "
                             f"(known: {', '.join(names)})")
    try:
        return RewardWeights(**reward)
    except ValueError as exc:
        raise ParamError(f"reward.{exc}") from None
