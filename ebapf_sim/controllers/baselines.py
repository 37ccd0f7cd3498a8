"""Baseline escape strategies to compare EB-APF with: classical APF plus a classic way out of a minimum.

* ``random_walk`` (:class:`RandomWalkController`), after Barraquand & Latombe's randomized path
  planner: at an equilibrium the attraction is switched off for ``walk_s`` seconds and the robot
  follows a random direction (uniform on the circle, redrawn every ``walk_turn_s``), with the
  obstacle repulsion still added so that it does not ram a wall; then it falls back to plain APF.
* ``virtual_target`` (:class:`VirtualTargetController`), the "virtual local target" idea: at an
  equilibrium the robot is attracted to a point ``vt_offset_m`` to the side of it (perpendicular
  to the direction of the goal) instead of the goal, until it gets within ``vt_reach_m`` of that
  point or ``vt_timeout_s`` has passed; then it falls back to plain APF.

Both keep APF's field, tracking and equilibrium detector; an equilibrium detected during an escape
starts a fresh one. All randomness comes from the controller's episode generator, so a seed fixes
the run. Like every controller they see only the robot's own map and never import pymunk or rerun.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from ebapf_sim.controllers.apf import ApfController, ApfParams
from ebapf_sim.controllers.registry import register
from ebapf_sim.field import FieldSample
from ebapf_sim.geometry import xy
from ebapf_sim.types import Event, Observation, TaskInfo
from ebapf_sim.validate import require_positive

VT_SIDES = ("free", "random")


def _steps(seconds: float, dt_s: float) -> int:
    """A duration as a whole number (>= 1) of control steps."""
    return max(1, round(seconds / dt_s))


@dataclass(frozen=True, slots=True, kw_only=True)
class RandomWalkParams(ApfParams):
    """Random-walk escape: classical APF's parameters plus the walk's.

    Attributes:
        walk_s: duration of one random walk (s).
        walk_turn_s: the walk's direction is redrawn this often (s).
        walk_force_n: magnitude of the virtual force along the walk direction (N); at ``f_sat_n`` or
            above the robot walks at the cruise speed ``v_mps``.
        max_equilibria: 0, never give up (the episode ends at the goal or at ``max_steps``).
    """

    walk_s: float = 3.0
    walk_turn_s: float = 1.0
    walk_force_n: float = 1.0
    max_equilibria: int = 0

    def __post_init__(self) -> None:
        ApfParams.__post_init__(self)
        require_positive(self, ("walk_s", "walk_turn_s", "walk_force_n"))


@register("random_walk")
class RandomWalkController(ApfController):
    """Classical APF that answers an equilibrium with a burst of random motion."""

    name = "random_walk"
    Params = RandomWalkParams
    params: RandomWalkParams

    def reset(self, *, rng: np.random.Generator, task: TaskInfo) -> None:
        super().reset(rng=rng, task=task)
        self.walks = 0
        self._walk_end: int | None = None  # step at which the current walk ends (None: not walking)
        self._next_turn = 0
        self._direction = np.zeros(2)

    @property
    def walking(self) -> bool:
        """Whether a random walk is under way."""
        return self._walk_end is not None

    def before_sample(self, obs: Observation, events: list[Event]) -> bool:
        if self._walk_end is None:
            return False
        if obs.step >= self._walk_end:
            self._walk_end = None
            events.append(Event("walk_ended", obs.step, xy(obs.position), f"random walk {self.walks} ended"))
        elif obs.step >= self._next_turn:
            self._turn(obs.step)
        return False

    def on_equilibrium(self, obs: Observation, sample: FieldSample, events: list[Event]) -> bool:
        self.walks += 1
        self._walk_end = obs.step + _steps(self.params.walk_s, self.task.dt_s)
        angle = self._turn(obs.step)
        events.append(Event("walk_started", obs.step, xy(obs.position),
                            f"random walk {self.walks} for {self.params.walk_s:g} s, first heading "
                            f"{math.degrees(angle):+.1f} deg", (("angle_deg", math.degrees(angle)),)))
        return True  # the force changes now: have the step re-sample

    def sample(self, obs: Observation) -> FieldSample:
        s = super().sample(obs)
        if not self.walking:
            return s
        return dataclasses.replace(s, f_att=np.zeros(2), f_src=self._direction * self.params.walk_force_n)

    def _turn(self, step: int) -> float:
        """Draw a new walk direction (uniform angle); return the angle (rad)."""
        angle = float(self.rng.uniform(-math.pi, math.pi))
        self._direction = np.array([math.cos(angle), math.sin(angle)])
        self._next_turn = step + _steps(self.params.walk_turn_s, self.task.dt_s)
        return angle


@dataclass(frozen=True, slots=True, kw_only=True)
class VirtualTargetParams(ApfParams):
    """Virtual-target escape: classical APF's parameters plus the side target's.

    Attributes:
        vt_offset_m: distance of the virtual target from the robot, perpendicular to the
            direction of the goal (m).
        vt_timeout_s: the target is dropped after this long even if not reached (s).
        vt_reach_m: the target counts as reached within this distance of the robot's centre (m).
        vt_side: which side: ``free``, the side whose straight run from the robot keeps farther
            from the obstacles known so far (ties, e.g. nothing known on either side, are broken
            at random); or ``random``, a fair coin.
        max_equilibria: 0, never give up (the episode ends at the goal or at ``max_steps``).
    """

    vt_offset_m: float = 2.0
    vt_timeout_s: float = 8.0
    vt_reach_m: float = 0.3
    vt_side: str = "free"
    max_equilibria: int = 0

    def __post_init__(self) -> None:
        ApfParams.__post_init__(self)
        require_positive(self, ("vt_offset_m", "vt_timeout_s", "vt_reach_m"))
        if self.vt_side not in VT_SIDES:
            raise ValueError(f"vt_side: must be one of {', '.join(VT_SIDES)} (got {self.vt_side!r})")


@register("virtual_target")
class VirtualTargetController(ApfController):
    """Classical APF that answers an equilibrium by heading for a temporary target to one side."""

    name = "virtual_target"
    Params = VirtualTargetParams
    params: VirtualTargetParams

    def reset(self, *, rng: np.random.Generator, task: TaskInfo) -> None:
        super().reset(rng=rng, task=task)
        self.targets = 0
        self.target: np.ndarray | None = None
        self._deadline = 0

    def before_sample(self, obs: Observation, events: list[Event]) -> bool:
        if self.target is None:
            return False
        if math.dist(xy(obs.position), xy(self.target)) <= self.params.vt_reach_m:
            events.append(Event("target_reached", obs.step, xy(obs.position), f"virtual target {self.targets} "
                                "reached"))
            self.target = None
        elif obs.step >= self._deadline:
            events.append(Event("target_timeout", obs.step, xy(obs.position), f"virtual target {self.targets} "
                                f"dropped after {self.params.vt_timeout_s:g} s"))
            self.target = None
        return False

    def on_equilibrium(self, obs: Observation, sample: FieldSample, events: list[Event]) -> bool:
        self.target = self.choose_target(obs)
        self.targets += 1
        self._deadline = obs.step + _steps(self.params.vt_timeout_s, self.task.dt_s)
        tx, ty = xy(self.target)
        events.append(Event("target_set", obs.step, xy(obs.position),
                            f"virtual target {self.targets} at ({tx:.2f}, {ty:.2f})",
                            (("target_x", tx), ("target_y", ty))))
        return True  # the force changes now: have the step re-sample

    def sample(self, obs: Observation) -> FieldSample:
        if self.target is None:
            return super().sample(obs)
        return self.field.sample(float(obs.position[0]), float(obs.position[1]), obs.grid, self.target,
                                 self.active_sources())

    def choose_target(self, obs: Observation) -> np.ndarray:
        """The virtual target for an equilibrium at ``obs.position`` (inside the bounds)."""
        left, right = self.side_points(obs.position)
        if self.params.vt_side == "free":
            cap = self.params.vt_offset_m
            free_l = obs.grid.line_clearance(obs.position, left, cap)
            free_r = obs.grid.line_clearance(obs.position, right, cap)
            if abs(free_l - free_r) > obs.grid.cell_m:
                return left if free_l > free_r else right
        return left if self.rng.random() < 0.5 else right

    def side_points(self, position: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The two candidate targets, left and right of the goal direction, clipped to the bounds."""
        pos = np.asarray(position, dtype=float)
        to_goal = self.task.goal - pos
        norm = float(np.hypot(*to_goal))
        ux, uy = (float(to_goal[0]) / norm, float(to_goal[1]) / norm) if norm > 0 else (1.0, 0.0)
        side = np.array([-uy, ux]) * self.params.vt_offset_m
        xmin, ymin, xmax, ymax = self.task.bounds
        margin = self.task.robot_radius_m
        lo, hi = np.array([xmin + margin, ymin + margin]), np.array([xmax - margin, ymax - margin])
        return np.clip(pos + side, lo, hi), np.clip(pos - side, lo, hi)

