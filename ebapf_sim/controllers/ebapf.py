"""EB-APF (ISCIIA 2020): break equilibria with a random proximal repulsive source."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ebapf_sim.controllers.apf import ApfController, ApfParams
from ebapf_sim.controllers.registry import register
from ebapf_sim.controllers.sources import (
    VANISH_RULES,
    draw_source_angle,
    has_vanished,
    point_a_angle,
    vanished_event,
)
from ebapf_sim.field import FieldSample, PotentialField
from ebapf_sim.geometry import xy
from ebapf_sim.types import Event, Observation, TaskInfo, VirtualSource
from ebapf_sim.validate import require_nonnegative, require_positive


@dataclass(frozen=True, slots=True, kw_only=True)
class EbapfParams(ApfParams):
    """EB-APF parameters: classical APF's, plus the virtual source's.

    Attributes:
        source_offset_m: distance from the robot at which a source is placed (m); the paper's R.
        sigma_deg: standard deviation of the source angle around point A (degrees).
        source_kr: Khatib gain of a source (N·m).
        source_rho0_m: influence range of a source, as clearance from it (m); must exceed
            ``source_offset_m`` plus the robot radius so that the source still reaches the robot
            after it has moved.
        source_fmax_n: cap on one source's force (N); keeps obstacle repulsion dominant near contact.
        vanish: when a source disappears: ``spawn`` | ``influence`` | ``literal`` (see
            :mod:`ebapf_sim.controllers.sources`).
        max_equilibria: 0, never give up (the episode ends at the goal or at ``max_steps``).
    """

    source_offset_m: float = 1.0
    sigma_deg: float = 30.0
    source_kr: float = 5.0
    source_rho0_m: float = 2.5
    source_fmax_n: float = 5.0
    vanish: str = "spawn"
    max_equilibria: int = 0

    def __post_init__(self) -> None:
        ApfParams.__post_init__(self)
        require_positive(self, ("source_offset_m", "source_kr", "source_rho0_m", "source_fmax_n"))
        require_nonnegative(self, ("sigma_deg",))
        if self.vanish not in VANISH_RULES:
            raise ValueError(f"vanish: must be one of {', '.join(VANISH_RULES)} (got {self.vanish!r})")


@register("ebapf")
class EbapfController(ApfController):
    """Classical APF plus the paper's equilibrium-breaking virtual sources."""

    name = "ebapf"
    Params = EbapfParams
    params: EbapfParams

    def reset(self, *, rng: np.random.Generator, task: TaskInfo) -> None:
        super().reset(rng=rng, task=task)
        p = self.params
        if p.source_rho0_m <= p.source_offset_m + task.robot_radius_m:
            raise ValueError(f"source_rho0_m: must exceed source_offset_m + robot radius = "
                             f"{p.source_offset_m + task.robot_radius_m:g} m or the source cannot reach the robot")
        self.sources: list[VirtualSource] = []
        self._next_id = 0

    def _make_field(self, task: TaskInfo) -> PotentialField:
        return PotentialField(self.params, robot_radius_m=task.robot_radius_m,
                              source_fmax_n=self.params.source_fmax_n)

    def active_sources(self) -> tuple[VirtualSource, ...]:
        return tuple(self.sources)

    def before_sample(self, obs: Observation, events: list[Event]) -> bool:
        if not self.sources:
            return False
        keep = []
        for s in self.sources:
            if has_vanished(self.params.vanish, s, obs.position, self.task.robot_radius_m):
                events.append(vanished_event(s, obs.step, f"vanished ({self.params.vanish} rule) after "
                                                          f"{obs.step - s.born_step} steps"))
            else:
                keep.append(s)
        changed = len(keep) != len(self.sources)
        self.sources = keep
        return changed

    def on_equilibrium(self, obs: Observation, sample: FieldSample, events: list[Event]) -> bool:
        # a source that did not break this equilibrium is replaced
        events.extend(vanished_event(s, obs.step, "replaced") for s in self.sources)
        self.sources = [self.make_source(obs, sample)]
        s = self.sources[0]
        events.append(Event("source_injected", obs.step, s.position,
                            f"source {s.ident} at {s.angle_deg:+.1f} deg, {s.radius_m:g} m from the robot",
                            (("source", s.ident), ("angle_deg", s.angle_deg), ("distance_m", s.radius_m))))
        return True

    def point_a(self, obs: Observation, sample: FieldSample) -> float:
        """Angle of point A; without a known obstacle, the direction opposite to the pull."""
        if sample.nearest is not None:
            return point_a_angle(obs.position, sample.nearest)
        return math.atan2(-float(sample.f_att[1]), -float(sample.f_att[0]))

    def make_source(self, obs: Observation, sample: FieldSample) -> VirtualSource:
        """A new source ``source_offset_m`` (the paper's R) from the robot, its angle drawn around point A."""
        p = self.params
        R = p.source_offset_m
        theta = draw_source_angle(self.rng, self.point_a(obs, sample), p.sigma_deg)
        x, y = xy(obs.position)
        src = VirtualSource(ident=self._next_id, position=(x + R * math.cos(theta), y + R * math.sin(theta)),
                            spawn_point=(x, y), radius_m=R, gain=p.source_kr,
                            influence_m=p.source_rho0_m, born_step=obs.step, angle_deg=math.degrees(theta))
        self._next_id += 1
        self.sources_injected += 1
        return src
