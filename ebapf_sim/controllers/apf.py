"""Classical APF: follow the negative gradient of the known potential; stop at an equilibrium."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ebapf_sim.controllers.equilibrium import EquilibriumDetector
from ebapf_sim.controllers.registry import register
from ebapf_sim.field import IMAGE_SIDE, FieldParams, FieldSample, PotentialField
from ebapf_sim.geometry import xy
from ebapf_sim.types import Command, ControlTrace, Event, FieldImage, Observation, TaskInfo, VirtualSource
from ebapf_sim.validate import require_positive


@dataclass(frozen=True, slots=True, kw_only=True)
class ApfParams(FieldParams):
    """Parameters of classical APF (every one settable with ``--set NAME=VALUE``).

    The potential field's own (``ka``, ``q_n``, ``d_max_m``, ``kr``, ``rho0_m``, ``rho_min_m``: see
    :class:`~ebapf_sim.field.FieldParams`), then:

    Attributes:
        v_mps: cruise speed the robot tracks along ``-grad U`` (m/s).
        f_sat_n: field magnitude at which the tracked speed reaches ``v_mps`` (N); weaker fields move
            the robot proportionally slower, so it settles smoothly at an equilibrium.
        kv: velocity-tracking gain (1/s): force = mass * kv * (v_desired - v).
        eq_window_s: progress window of the equilibrium detector (s).
        eq_progress_m: net displacement over the window below which the robot is stuck (m).
        max_equilibria: give up after this many detected equilibria (0: never).
        max_waits: in a world that moves (the map forgets: ``map_forget``), equilibria not counted
            towards ``max_equilibria``: there an equilibrium may be a wait for a mover or another robot to
            pass, so the controller keeps waiting this many detection windows before it gives up (a real
            minimum, or two robots deadlocked, still ends). A static world's map keeps every hit, and
            nothing is waited for.
    """

    v_mps: float = 0.8
    f_sat_n: float = 1.0
    kv: float = 8.0
    eq_window_s: float = 2.0
    eq_progress_m: float = 0.15
    max_equilibria: int = 1
    max_waits: int = 5

    def __post_init__(self) -> None:
        FieldParams.__post_init__(self)
        require_positive(self, ("v_mps", "f_sat_n", "kv", "eq_window_s", "eq_progress_m"))
        if self.max_equilibria < 0:
            raise ValueError("max_equilibria: must be >= 0")
        if self.max_waits < 0:
            raise ValueError("max_waits: must be >= 0")


@register("apf")
class ApfController:
    """Classical APF on the robot's own map, with motion-based equilibrium detection."""

    name = "apf"
    Params = ApfParams

    def __init__(self, params: ApfParams | None = None):
        self.params = params or self.Params()

    # -- lifecycle ------------------------------------------------------------------------------
    def reset(self, *, rng: np.random.Generator, task: TaskInfo) -> None:
        self.rng = rng
        self.task = task
        self.field = self._make_field(task)
        self._goal_xy = xy(task.goal)
        self.detector = EquilibriumDetector(window_steps=max(1, round(self.params.eq_window_s / task.dt_s)),
                                            progress_m=self.params.eq_progress_m)
        self.equilibria = 0
        self.sources_injected = 0
        self.waits = 0

    def counters(self) -> dict[str, int]:
        """Episode totals: equilibria detected and virtual sources injected."""
        return {"equilibria": self.equilibria, "sources_injected": self.sources_injected}

    def _make_field(self, task: TaskInfo) -> PotentialField:
        return PotentialField(self.params, robot_radius_m=task.robot_radius_m)

    # -- hooks for subclasses -------------------------------------------------------------------
    def active_sources(self) -> tuple[VirtualSource, ...]:
        return ()

    def before_sample(self, obs: Observation, events: list[Event]) -> bool:
        """Update internal state before the field is read; return whether the sources changed."""
        return False

    def on_equilibrium(self, obs: Observation, sample: FieldSample, events: list[Event]) -> bool:
        """React to a detected equilibrium; return whether the sources changed."""
        return False

    # -- the step -------------------------------------------------------------------------------
    def act(self, obs: Observation) -> tuple[Command, ControlTrace]:
        events: list[Event] = []
        changed = self.before_sample(obs, events)
        sample = self.sample(obs)
        x, y = obs.position.tolist()
        gx, gy = self._goal_xy
        at_goal = math.hypot(x - gx, y - gy) <= self.task.goal_tolerance_m
        eq = self.detector.update((x, y), at_goal=at_goal)
        give_up = False
        if eq:
            self.equilibria += 1
            mx = self.params.max_equilibria
            max_waits = getattr(self.params, "max_waits", 0)  # a subclass that never gives up need not have it
            moving = bool(mx) and obs.grid.forget and self.waits < max_waits
            self.waits += moving
            events.append(Event("equilibrium", obs.step, xy(obs.position),
                                f"no progress over {self.params.eq_window_s:g} s, |F| = "
                                f"{float(np.hypot(*sample.f_total)):.3f} N"
                                + (f" (a world that moves: wait {self.waits} of {max_waits})" if moving else "")))
            if mx and self.equilibria - self.waits >= mx:
                give_up = True
            elif self.on_equilibrium(obs, sample, events):
                changed = True
                sample = self.sample(obs)
        f_total = sample.f_total
        force = self.track(obs, f_total)
        trace = ControlTrace(f_att=sample.f_att, f_rep=sample.f_rep, f_src=sample.f_src, f_total=f_total,
                             clearance_m=sample.clearance_m, equilibrium=eq, events=tuple(events),
                             sources=self.active_sources(), sources_changed=changed)
        return Command(force=force, give_up=give_up), trace

    def sample(self, obs: Observation) -> FieldSample:
        return self.field.sample(float(obs.position[0]), float(obs.position[1]), obs.grid, self.task.goal,
                                 self.active_sources())

    def track(self, obs: Observation, f: np.ndarray) -> np.ndarray:
        """Force that makes the body track speed ``v_mps * min(1, |F|/f_sat_n)`` along ``F``."""
        p = self.params
        fx, fy = float(f[0]), float(f[1])
        n = math.hypot(fx, fy)
        scale = p.v_mps / max(n, p.f_sat_n)
        k = self.task.robot_mass_kg * p.kv
        vx, vy = obs.velocity.tolist()
        return np.array([k * (fx * scale - vx), k * (fy * scale - vy)])

    def field_image(self, obs: Observation) -> FieldImage:
        return self.field.image(obs.grid, self.task.goal, self.active_sources(), max_side=IMAGE_SIDE)

