"""``ebapf_plus``: an APF whose attraction is a navigation function on the known map, plus the paper's sources.

The field (``r`` the robot radius, ``D`` the navigation function of
:mod:`~ebapf_sim.controllers.ebapf_plus.navigation`):

* attraction: the paper's capped quadratic applied to ``D`` instead of the straight-line distance,
  ``U_att = ka D^2 / 2`` for ``D <= d_max_m``, then ``ka d_max_m^2 / 2 + q_n (D - d_max_m)``; its force
  ``-U_att'(D) grad D / |grad D|`` (the paper's magnitude, ``ka D`` capped at ``q_n``, along the
  steepest descent of ``D``; the exact gradient wherever no clearance cost applies, where
  ``|grad D| = 1``) drives the robot along the cheapest known way to the goal (unknown space
  counted free), which has no local minimum on what is known. Capping it at ``q_n`` is what lets the
  repulsion below hold the robot off a wall that the plan leads into (a gap narrower than the
  robot, tried because there is no other known way);
* repulsion: Khatib's law with a range of twice the stopping distance ``d_stop = v dt + v^2 m /
  (2 F_max)`` (one control period at cruise speed, then full braking: 0.072 m for the default
  robot) and the gain at which, at ``d_stop``, it equals the largest push the other terms can give,
  the full pull plus a capped source (``kr = (q_n + source_fmax_n) (2 d_stop)^3 / 4``), the clearance
  measured as if the robot were half a map cell larger (a known cell's centre may lie that far
  behind the wall's surface): a safety layer that turns the robot round before it touches, and
  leaves the middle of a passage the robot fits in (a 1 m door for a 0.5 m robot: 0.25 m on each
  side) free of repulsion, so the passage is not a ridge of the potential;
* the paper's proximal source at every equilibrium that is still detected (with a fresh search
  of the navigation function there), exactly as :class:`~ebapf_sim.controllers.ebapf.EbapfController`.

The trace's ``viz`` draws the planned path (``/controller/NAME/path``) and the plan's state; the
field image shows ``U_att(D) + U_rep + U_src`` (inside the search window ``D`` is the searched one,
outside it the heuristic's lower bound).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ebapf_sim.controllers.ebapf import EbapfController
from ebapf_sim.controllers.ebapf_plus.navigation import NavigationFunction
from ebapf_sim.controllers.ebapf_plus.params import EbapfPlusParams
from ebapf_sim.field import (
    IMAGE_SIDE,
    FieldParams,
    FieldSample,
    PotentialField,
    capped_quadratic,
    capped_quadratic_array,
)
from ebapf_sim.grid import OccupancyGrid
from ebapf_sim.types import Command, ControlTrace, Event, FieldImage, Observation, TaskInfo, Viz


def stopping_distance(v_mps: float, task: TaskInfo) -> float:
    """How far the robot runs at cruise speed ``v_mps`` before it can stop: one control period, then full braking."""
    return v_mps * task.dt_s + v_mps * v_mps * task.robot_mass_kg / (2.0 * task.max_force_n)


class EbapfPlusController(EbapfController):
    """EB-APF on a navigation function: attraction along the cheapest known way, short repulsion, paper sources."""

    name = "ebapf_plus"
    Params = EbapfPlusParams
    params: EbapfPlusParams

    # The mechanisms, as class attributes so that an ablation (tools/eval_plus.py) can switch one off
    # in a subclass without a user-facing parameter.
    NAVIGATION = True  # attraction from D (off: from the straight-line distance, as in the paper)
    LEARN = True  # searches raise the stored cost-to-go (off: the window's rim starts at straight-line values)
    SOURCES = True  # the paper's source at an equilibrium
    REPULSION = True  # the short Khatib layer (off: no obstacle repulsion at all)

    # -- lifecycle ------------------------------------------------------------------------------
    def reset(self, *, rng: np.random.Generator, task: TaskInfo) -> None:
        super().reset(rng=rng, task=task)
        self.nav: NavigationFunction | None = None
        self._replan_now = False
        self._viz: Viz | None = None

    def counters(self) -> dict[str, int]:
        """Episode totals: equilibria, sources injected, searches of the navigation function."""
        return {"equilibria": self.equilibria, "sources_injected": self.sources_injected,
                "replans": self.nav.replans if self.nav is not None else 0}

    def _make_field(self, task: TaskInfo, map_cell_m: float = 0.0) -> PotentialField:
        """The repulsion (and sources): range twice the stopping distance, clearance measured from a disc
        of radius ``r + s / 2`` (a known cell's centre may lie half a map cell ``s`` behind its wall)."""
        p = self.params
        rho0 = 2.0 * stopping_distance(p.v_mps, task)
        if p.rho_min_m >= rho0:
            raise ValueError(f"rho_min_m: must be < twice the stopping distance = {rho0:g} m (the repulsion's range)")
        kr = (p.q_n + p.source_fmax_n) * rho0 ** 3 / 4.0  # equals the largest virtual push at rho0 / 2
        fp = FieldParams(ka=p.ka, q_n=p.q_n, d_max_m=p.d_max_m, kr=kr, rho0_m=rho0, rho_min_m=p.rho_min_m)
        return PotentialField(fp, robot_radius_m=task.robot_radius_m + 0.5 * map_cell_m,
                              source_fmax_n=p.source_fmax_n)

    # -- hooks ----------------------------------------------------------------------------------
    def before_sample(self, obs: Observation, events: list[Event]) -> bool:
        changed = super().before_sample(obs, events)
        if not self.NAVIGATION:
            return changed
        if self.nav is None:
            t = self.task
            self.field = self._make_field(t, obs.grid.cell_m)
            self.nav = NavigationFunction(bounds=t.bounds, goal=t.goal, robot_radius_m=t.robot_radius_m,
                                          map_cell_m=obs.grid.cell_m, sensor_range_m=t.sensor_range_m,
                                          learn=self.LEARN)
        x, y = float(obs.position[0]), float(obs.position[1])
        if self._replan_now or self.nav.stale(x, y, obs.grid, obs.new_cells):
            self._replan(obs)
        return changed

    def _replan(self, obs: Observation) -> None:
        self.nav.replan(float(obs.position[0]), float(obs.position[1]), obs.grid)
        self._replan_now = False
        path = tuple((float(px), float(py)) for px, py in self.nav.path)
        d = self.nav.sample(float(obs.position[0]), float(obs.position[1]))[0]
        self._viz = Viz(points=(("path", path),),
                        text=(("plan", f"search {self.nav.replans} at step {obs.step}: D = {d:.1f} m"),))

    def on_equilibrium(self, obs: Observation, sample: FieldSample, events: list[Event]) -> bool:
        changed = False
        if self.nav is not None:
            self._replan(obs)
            changed = True
        if self.SOURCES:
            changed = super().on_equilibrium(obs, sample, events) or changed
        return changed

    # -- the field ------------------------------------------------------------------------------
    def attraction(self, d: float) -> tuple[float, float]:
        """``(U_att, dU_att/dD)`` of the paper's capped quadratic at navigation distance ``d``."""
        p = self.params
        return capped_quadratic(d, p.ka, p.d_max_m, p.q_n)

    def sample(self, obs: Observation) -> FieldSample:
        base = super().sample(obs)
        f_rep = base.f_rep if self.REPULSION else np.zeros(2)
        u_rep = base.u_rep if self.REPULSION else 0.0
        if self.nav is None or self.nav.D is None:
            return FieldSample(base.u_att, u_rep, base.u_src, base.f_att, f_rep, base.f_src, base.clearance_m,
                               base.nearest)
        d, gx, gy = self.nav.sample(float(obs.position[0]), float(obs.position[1]))
        u, du = self.attraction(d)
        k = du / max(math.hypot(gx, gy), 1e-12)  # the paper's magnitude along -grad D
        return FieldSample(u, u_rep, base.u_src, np.array([-k * gx, -k * gy]), f_rep, base.f_src,
                           base.clearance_m, base.nearest)

    def act(self, obs: Observation) -> tuple[Command, ControlTrace]:
        cmd, trace = super().act(obs)
        return cmd, dataclasses.replace(trace, viz=self._viz)

    def field_image(self, obs: Observation) -> FieldImage:
        """``U_att(D) + U_rep + U_src`` at the display samples (every ``stride``-th cell centre)."""
        grid = obs.grid
        goal = self.task.goal
        full = self.field.image(grid, goal, self.active_sources(), max_side=IMAGE_SIDE)
        if self.nav is None:
            return full
        empty = getattr(self, "_empty", None)
        if empty is None or empty.shape != grid.shape:
            empty = self._empty = OccupancyGrid(self.task.bounds, grid.cell_m)
        att = self.field.image(empty, goal, (), max_side=IMAGE_SIDE)
        rest_u = full.u.astype(float) - att.u
        rest_fx = full.fx.astype(float) - att.fx
        rest_fy = full.fy.astype(float) - att.fy
        if not self.REPULSION:
            rest_u, rest_fx, rest_fy = (a - b for a, b in zip((rest_u, rest_fx, rest_fy),
                                                               self._rep_image(grid, goal), strict=True))
        ny, nx = full.u.shape
        xs = full.x0 + (np.arange(nx) + 0.5) * full.cell_m
        ys = full.y0 + (np.arange(ny) + 0.5) * full.cell_m
        D = self.nav.values_at(xs, ys)
        p = self.params
        u_att = capped_quadratic_array(D, p.ka, p.d_max_m, p.q_n)[0]
        gy_, gx_ = np.gradient(D, full.cell_m) if min(ny, nx) > 1 else (np.zeros_like(D),) * 2
        k = capped_quadratic_array(D, p.ka, p.d_max_m, p.q_n)[1] / np.maximum(np.hypot(gx_, gy_), 1e-12)
        u = u_att + rest_u
        fx = -k * gx_ + rest_fx
        fy = -k * gy_ + rest_fy
        return FieldImage(u=u.astype(np.float32), fx=fx.astype(np.float32), fy=fy.astype(np.float32),
                          x0=full.x0, y0=full.y0, cell_m=full.cell_m)

    def _rep_image(self, grid: OccupancyGrid, goal: np.ndarray) -> tuple[np.ndarray, ...]:
        with_src = self.field.image(self._empty, goal, self.active_sources(), max_side=IMAGE_SIDE)
        full = self.field.image(grid, goal, self.active_sources(), max_side=IMAGE_SIDE)
        return tuple(a.astype(float) - b for a, b in zip((full.u, full.fx, full.fy),
                                                          (with_src.u, with_src.fx, with_src.fy), strict=True))
