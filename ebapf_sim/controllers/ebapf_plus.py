"""EB-APF with minima memory and a boundary-following field (``ebapf_plus``, alias ``ebapf_mem``).

The paper's EB-APF breaks *point-like* equilibria with a random proximal repulsive source, but a
trap larger than the source radius ``R`` (a U-shape, staggered walls, a corridor bend) pulls the
robot straight back to the same minimum. This controller keeps the paper's mechanism and adds:

1. **Memory of visited minima.** Every detected equilibrium is remembered as a disc ``(x, y, radius)``
   (an equilibrium inside a remembered disc is a revisit: the visit count grows, and so does the radius,
   by ``mem_growth`` up to ``mem_radius_max``). Each remembered minimum adds a *bump* to the potential
   (a conservative hill ``U_mem``, force ``mem_gain*visits*(1 - d/radius)`` capped at ``mem_fmax``), so
   the descent is steered off places where it has already stalled; except at a *passage* minimum (one
   where the robot, when it stalled there, fitted along the line toward the goal: see 2.), which a bump
   would close.
2. **The paper's source first.** An equilibrium at a new place, before ``follow_after`` visits, at a
   *passage* minimum (one where, at some visit, the robot fitted along the line toward the goal: a
   passage held shut by repulsion, probed over ``passage_probe_m``; see ``passage_follow_after``), or
   (with ``leave_memory`` off) right after a follow phase from this minimum led back to it, is handled
   exactly as in EB-APF: a random source, Gaussian angle around point A. The passage probe is
   ``passage_probe_m`` (2.5 m) long, so that it must reach *through* the gap: a shorter probe also
   fits in the corner of a dead end and latched such minima as passages, where the robot then
   cycled on random sources forever.
3. **Boundary following as a field.** Otherwise (the source did not break it: the trap is larger than
   ``R``) the controller switches to ``follow`` mode. The field then is: obstacle repulsion (unchanged),
   the attraction scaled by ``follow_att_scale``, a conservative *hold* potential that pulls the robot
   back toward the followed obstacle when its clearance exceeds ``follow_clearance``
   (``U_hold = k*(c - c_f)^2 / 2``, force capped at ``follow_hold_fmax``), and a non-conservative
   *vortex* force of constant magnitude ``follow_vortex`` tangent to the followed obstacle, turning in
   the direction ``follow_dir`` (+1: counter-clockwise around the obstacle, which is on the robot's
   left; -1: clockwise). The followed point is the nearest known cell on the followed side of the robot
   (a half-plane test against the last tangent), so the robot does not swap walls in narrow passages.
4. **A DistBug-like leave condition.** Let ``F`` be how far the robot could go straight toward the goal
   in the known map (clearance ``leave_clearance``, at most ``leave_look_m``). Follow mode ends (back to
   ``descent``) when ``F >= min(d, leave_free_m)`` and ``d - F`` (the *reach*) is below the *leave
   bound* by ``leave_margin``. The bound is the reach at the stuck point (the robot can now reach a
   point closer to the goal than it could from where it stalled) and, with ``leave_memory``, also the
   reach at which the last follow phase from the same minimum left (DistBug's ``d_min`` rule carried
   across phases: a leave that led back into this basin was no progress, so the next follow from here
   goes the same way, past that leave point, and leaves only where it does better by ``leave_margin``;
   the bounds fall monotonically, which breaks leave-and-return cycles on one minimum).
5. **Turning direction.** Chosen at entry: the direction remembered for this minimum if any (the way
   that last left from here, or the other way after a failed phase); otherwise the side toward which an
   *optimistic wavefront* leaves the stuck point (a shortest path to the goal on the known map, on a
   ``wavefront_cell_m`` grid, unknown space counted free, obstacles grown by the robot radius: the
   freespace assumption of D*-style planners; its direction ``wavefront_look_m`` along the path is
   compared with the wall tangent, and decides if the cosine exceeds ``wavefront_tie``; it knows the
   walls already seen, so it does not send the robot back the way it came); otherwise Tangent Bug's heuristic:
   sweep the scan both ways from the ray toward the goal to the end ``O`` of the contour that blocks
   it (the first beam that hits nothing or whose hit point jumps by more than ``endpoint_jump_m``) and
   go round the side with the smaller ``|x - O| + |O - goal|`` (if the two differ by more than
   ``endpoint_tie_m``; 0 turns this off); then the side with more free space in the current scan, then
   the side whose tangent points toward the goal, then a draw from the episode generator. It is
   reversed once when the followed obstacle turns out to be the world border (known from the bounds:
   an obstacle attached to the border is not got round that way), unless the optimistic wavefront from
   there still leaves in the current direction (in a maze or corridor every wall reaches the border,
   and the reversal turned the robot onto the long way), and that direction is then remembered. A
   follow phase that exceeds its budget
   (``follow_budget_m``, doubled for each further follow from the same minimum) or comes back to the
   stuck point (``loop_radius``, along the same wall: the followed cell is also within ``loop_radius`` of
   the one followed at the stuck point, so passing the stuck point on the opposite wall of a corridor is
   not a loop) ends without leaving; the next one from that minimum goes the other way (after a loop,
   with the remembered leave bound forgotten: it was not reachable on this boundary).
6. **Goal-aware repulsion.** Within ``goal_rep_radius`` of the goal the obstacle repulsion and the bumps
   are multiplied by ``(d/goal_rep_radius)^2`` (exact gradient kept), so a goal close to a wall is
   reachable (Ge & Cui's remedy for "goal non-reachable with obstacles nearby").

Forces in the trace: ``f_att`` (scaled in follow mode), ``f_rep`` (obstacle), ``f_src`` = paper sources
+ remembered-minima bumps + hold + vortex; ``f_total`` is their sum and is what :meth:`track` follows.
:meth:`field_image` shows the conservative part of that field: attraction (scaled as used), obstacle
repulsion, paper sources, minima bumps and, in follow mode, the hold potential computed from the
distance transform of the whole known grid (the controller uses the followed side only; the vortex has
no potential and is not shown).

``ControlTrace.viz`` is drawn by the recorder: ``/controller/minima`` (circles of the remembered
minima), ``/controller/stuck_point``, ``/controller/followed_point``, ``/controller/mode``.
``ControlTrace.extra`` keys:

* ``mode``: ``"descent"`` or ``"follow"``.
* ``minima``: ``((x, y, radius_m, visits), ...)`` the remembered minima.
* ``follow_dir``: +1 / -1 in follow mode, 0 in descent.
* ``stuck_point``: ``(x, y)`` where the current follow phase started, or ``None``.
* ``stuck_distance_m``: distance from the stuck point to the goal (``nan`` in descent).
* ``followed_point``: ``(x, y)`` of the followed obstacle cell, or ``None``.
* ``f_vortex``, ``f_hold``, ``f_mem``: the parts of ``f_src`` (N, arrays of shape (2,)).
* ``follow_budget_m``, ``followed_m``: the budget of the current follow phase and the distance
  followed in it so far (0 in descent).
* ``leave_bound_m``: the leave bound of the current follow phase (m; ``nan`` in descent): it leaves
  once ``d - F`` is below it by ``leave_margin``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from ebapf_sim.controllers.ebapf import EbapfController, EbapfParams
from ebapf_sim.field import FieldSample
from ebapf_sim.geometry import xy as _xy
from ebapf_sim.grid import OccupancyGrid
from ebapf_sim.types import Command, ControlTrace, Event, FieldImage, Observation, TaskInfo, Viz

MODES = ("descent", "follow")


@dataclass(frozen=True, slots=True, kw_only=True)
class EbapfPlusParams(EbapfParams):
    """EB-APF+ parameters: EB-APF's, plus the memory and the boundary-following field.

    Attributes:
        mem_radius: radius of a newly remembered minimum (m); an equilibrium within a minimum's
            radius is a revisit.
        mem_growth: radius added to a minimum on every revisit (m).
        mem_radius_max: largest radius of a remembered minimum (m).
        mem_gain: force at the centre of a minimum's bump per visit (N); the bump's force falls
            linearly to 0 at its radius.
        mem_fmax: cap on the force of one minimum's bump (N).
        follow_after: visits of a minimum at which its equilibrium switches to follow mode (the first
            visit is always the paper's random source).
        follow_vortex: magnitude of the tangential (vortex) force in follow mode (N).
        follow_clearance: clearance to the followed obstacle beyond which the hold potential pulls
            back toward it (m).
        follow_hold_gain: stiffness of the hold potential (N/m).
        follow_hold_fmax: cap on the hold force (N).
        follow_att_scale: factor on the attractive potential in follow mode (0: off, 1: unchanged).
        follow_range: search radius for the followed obstacle, as clearance (m).
        follow_side_slack: how far (m) a cell may lie on the far side of the robot's heading line and
            still count as the followed side.
        follow_budget_m: distance a follow phase may last without meeting the leave condition (m); it
            then ends (back to descent) and the next follow from the same minimum goes the other way
            with twice the budget.
        loop_radius: a follow phase also ends when the robot comes back within this distance of the
            stuck point after having been farther than twice it (it went all the way round) (m).
        passage_probe_m: length of the line toward the goal probed at an equilibrium (m): if the robot
            fits along it (known map, ``passage_clearance``), the minimum is point-like (a passage held
            shut by repulsion) and is left to the paper's random sources, never to following; it must
            be long enough to reach through a gap (not merely into the corner of a dead end).
        passage_clearance: clearance the robot must keep along the probe to count as fitting (m).
        passage_follow_after: visits of a passage minimum from which follow mode is allowed there too
            (0: never; random sources are what opens a passage, and a follow phase started there
            cannot meet the leave condition, since the stuck point already sees far toward the goal).
        follow_tie: relative difference of free space below which the two turning directions count
            as equally open.
        endpoint_jump_m: jump between the hit points of adjacent beams that ends the contour blocking
            the ray toward the goal, for Tangent Bug's choice of the turning direction (m); 0 turns the
            choice off (free space decides first).
        endpoint_tie_m: difference of Tangent Bug's heuristic distances (``|x - O| + |O - goal|``) below
            which the two turning directions count as equally short (m).
        wavefront_cell_m: cell of the optimistic wavefront used to choose the turning direction (m): a
            shortest path to the goal on the known map, unknown space counted free, obstacles grown by
            the robot radius; the side toward which it leaves the stuck point is the side followed.
            0 turns it off (Tangent Bug's endpoint choice decides first).
        wavefront_look_m: how far along that path (m) its direction from the stuck point is taken.
        wavefront_tie: |cosine| between that direction and the wall tangent below which the wavefront
            does not decide (the path leaves straight away from the wall).
        leave_margin: how much closer to the goal than the stuck point the robot must be to leave (m).
        leave_free_m: least free straight run toward the goal needed to leave (m) (or the whole way).
        leave_look_m: how far along the line toward the goal free space is measured (m) (the sensor
            range by default).
        leave_clearance: clearance the robot must keep along that line from known obstacles (m).
        border_reverse: reverse once when the followed obstacle is the world border (bool).
        leave_memory: remember the reach at which a follow phase left its minimum; a later follow from
            that minimum goes the same way and must leave below it (bool; off: the next equilibrium there
            gets a paper source first, as before).
        goal_rep_radius: within this distance of the goal the obstacle repulsion and the minima bumps
            are scaled by ``(d/goal_rep_radius)**2`` (Ge & Cui's remedy for a goal near an obstacle;
            0 turns it off) (m).
        max_equilibria: 0, never give up.
    """

    mem_radius: float = 1.2
    mem_growth: float = 0.3
    mem_radius_max: float = 2.0
    mem_gain: float = 0.4
    mem_fmax: float = 1.2
    follow_after: int = 3
    follow_vortex: float = 2.0
    follow_clearance: float = 0.45
    follow_hold_gain: float = 6.0
    follow_hold_fmax: float = 3.0
    follow_att_scale: float = 0.0
    follow_range: float = 2.0
    follow_side_slack: float = 0.2
    follow_budget_m: float = 60.0
    loop_radius: float = 0.8
    passage_probe_m: float = 2.5
    passage_follow_after: int = 0
    passage_clearance: float = 0.05
    follow_tie: float = 0.15
    endpoint_jump_m: float = 1.0
    endpoint_tie_m: float = 0.1
    wavefront_cell_m: float = 0.2
    wavefront_look_m: float = 1.5
    wavefront_tie: float = 0.3
    leave_margin: float = 0.3
    leave_free_m: float = 0.5
    leave_look_m: float = 3.0
    leave_clearance: float = 0.05
    border_reverse: bool = True
    leave_memory: bool = True
    goal_rep_radius: float = 1.0
    max_equilibria: int = 0

    def __post_init__(self) -> None:
        EbapfParams.__post_init__(self)
        positive = ("mem_radius", "mem_radius_max", "follow_vortex", "follow_clearance", "follow_hold_gain",
                    "follow_hold_fmax", "follow_range", "follow_budget_m", "leave_free_m", "leave_clearance",
                    "passage_probe_m", "loop_radius", "leave_look_m")
        for name in positive:
            val = getattr(self, name)
            if not (isinstance(val, int | float) and math.isfinite(val) and val > 0):
                raise ValueError(f"{name}: must be a finite number > 0 (got {val!r})")
        nonneg = ("mem_growth", "mem_gain", "mem_fmax", "follow_att_scale", "follow_side_slack", "follow_tie",
                  "leave_margin", "goal_rep_radius", "passage_clearance", "endpoint_jump_m", "endpoint_tie_m",
                  "wavefront_cell_m", "wavefront_look_m", "wavefront_tie")
        for name in nonneg:
            val = getattr(self, name)
            if not (isinstance(val, int | float) and math.isfinite(val) and val >= 0):
                raise ValueError(f"{name}: must be a finite number >= 0 (got {val!r})")
        if self.mem_radius_max < self.mem_radius:
            raise ValueError("mem_radius_max: must be >= mem_radius")
        if self.follow_att_scale > 1:
            raise ValueError("follow_att_scale: must be in [0, 1]")
        if self.follow_tie >= 1:
            raise ValueError("follow_tie: must be in [0, 1)")
        if self.wavefront_tie >= 1:
            raise ValueError("wavefront_tie: must be in [0, 1)")
        if not isinstance(self.follow_after, int) or self.follow_after < 1:
            raise ValueError("follow_after: must be an integer >= 1")
        if not isinstance(self.passage_follow_after, int) or self.passage_follow_after < 0:
            raise ValueError("passage_follow_after: must be an integer >= 0")
        for name in ("border_reverse", "leave_memory"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name}: must be a bool")
        if self.follow_clearance >= self.follow_range:
            raise ValueError("follow_clearance: must be < follow_range")


@dataclass(slots=True)
class Minimum:
    """A remembered equilibrium: centre, radius, visits, last turning direction used there (0: none)."""

    x: float
    y: float
    radius: float
    visits: int = 1
    next_dir: int = 0
    budget_m: float = 0.0
    paper_next: bool = False  # a follow from here left toward the goal and came back: try a source first
    leave_reach: float = math.inf  # reach (d - F) where the last follow from here left: the next must beat it
    passage: bool = False  # the robot fitted along the line toward the goal when it stalled here: no bump


class EbapfPlusController(EbapfController):
    """EB-APF with memory of visited minima and a bug-like boundary-following field.

    "Memory-and-boundary EB-APF": the paper's random proximal sources break point-like equilibria; a
    minimum the robot stalls at again is remembered (a growing bump in the potential) and escaped by
    following the obstacle boundary with a vortex field until the robot is closer to the goal than
    where it stalled and has a free line toward it.
    """

    name = "ebapf_plus"
    Params = EbapfPlusParams
    params: EbapfPlusParams

    # -- lifecycle ------------------------------------------------------------------------------
    def reset(self, *, rng: np.random.Generator, task: TaskInfo) -> None:
        super().reset(rng=rng, task=task)
        self.minima: list[Minimum] = []
        self.mode = "descent"
        self._clear_follow()
        self._extra_f = (np.zeros(2), np.zeros(2), np.zeros(2))  # mem, hold, vortex

    def _clear_follow(self) -> None:
        self.follow_dir = 0
        self.stuck_point: tuple[float, float] | None = None
        self.stuck_distance = math.nan
        self.stuck_reach = math.nan  # goal distance of the farthest free point toward the goal from there
        self.leave_bound = math.nan  # a leave needs d - F below this (minus leave_margin)
        self._stuck_followed: np.ndarray | None = None  # the followed cell at the stuck point
        self.followed_point: np.ndarray | None = None
        self._tangent: np.ndarray | None = None
        self._last_pos: tuple[float, float] | None = None
        self.followed_m = 0.0
        self.budget_m = 0.0
        self._border_reversed = False
        self._minimum: Minimum | None = None
        self._loop_state = 0  # -1: must pass the stuck point first, 0: near it, 1: went away

    # -- helpers --------------------------------------------------------------------------------
    def _goal_distance(self, x: float, y: float) -> float:
        return math.hypot(x - float(self.task.goal[0]), y - float(self.task.goal[1]))

    def _find_minimum(self, x: float, y: float) -> Minimum | None:
        best, bd = None, math.inf
        for m in self.minima:
            d = math.hypot(x - m.x, y - m.y)
            if d <= m.radius and d < bd:
                best, bd = m, d
        return best

    def _on_border(self, pt: np.ndarray) -> bool:
        xmin, ymin, xmax, ymax = self.task.bounds
        tol = 0.15  # border hits mark the outermost cells, whose centres are half a cell inside
        x, y = float(pt[0]), float(pt[1])
        return x - xmin < tol or xmax - x < tol or y - ymin < tol or ymax - y < tol

    def _followed(self, obs: Observation) -> np.ndarray | None:
        """The nearest known cell on the followed side (None when there is none in range)."""
        p = self.params
        x, y = _xy(obs.position)
        cand = obs.grid.window(x, y, p.follow_range + self.task.robot_radius_m + obs.grid.cell_m)
        if cand.shape[0] == 0:
            return None
        rel = cand - np.array([x, y])
        d2 = rel[:, 0] ** 2 + rel[:, 1] ** 2
        if self._tangent is not None:
            tx, ty = float(self._tangent[0]), float(self._tangent[1])
            # the followed side: left of the heading for dir=+1, right for dir=-1
            lx, ly = -ty * self.follow_dir, tx * self.follow_dir
            side = rel[:, 0] * lx + rel[:, 1] * ly >= -p.follow_side_slack
            if side.any():
                rel, d2, cand = rel[side], d2[side], cand[side]
        k = int(np.argmin(d2))
        if math.sqrt(float(d2[k])) - self.task.robot_radius_m > p.follow_range:
            return None
        return cand[k]

    def _tangent_at(self, x: float, y: float, pt: np.ndarray, direction: int) -> np.ndarray:
        nx, ny = x - float(pt[0]), y - float(pt[1])
        n = math.hypot(nx, ny) or 1.0
        nx, ny = nx / n, ny / n
        return np.array([-ny * direction, nx * direction])

    def _choose_dir(self, obs: Observation, pt: np.ndarray, minimum: Minimum | None) -> tuple[int, str]:
        if minimum is not None and minimum.next_dir:
            return minimum.next_dir, "remembered for this minimum"
        x, y = _xy(obs.position)
        if self.params.wavefront_cell_m > 0:
            v = self._wavefront_heading(obs)
            if v is not None:
                t = self._tangent_at(x, y, pt, +1)
                cos = float(v[0] * t[0] + v[1] * t[1])
                if abs(cos) > self.params.wavefront_tie:
                    return (1 if cos > 0 else -1), "the way the optimistic shortest path leaves"
        if self.params.endpoint_jump_m > 0:
            cost = self._endpoint_costs(obs)
            if cost is not None and abs(cost[0] - cost[1]) > self.params.endpoint_tie_m:
                return (1 if cost[0] < cost[1] else -1), "shorter way round the blocking contour"
        t = self._tangent_at(x, y, pt, +1)
        scan = obs.scan
        c = np.cos(scan.angles) * t[0] + np.sin(scan.angles) * t[1]
        plus = float(np.sum(scan.ranges * np.clip(c, 0, None)))
        minus = float(np.sum(scan.ranges * np.clip(-c, 0, None)))
        if abs(plus - minus) > self.params.follow_tie * max(plus + minus, 1e-9):
            return (1 if plus > minus else -1), "more free space"
        gx, gy = float(self.task.goal[0]) - x, float(self.task.goal[1]) - y
        g = math.hypot(gx, gy) or 1.0
        tg = (t[0] * gx + t[1] * gy) / g
        if abs(tg) > 0.2:
            return (1 if tg > 0 else -1), "toward the goal"
        return (1 if self.rng.random() < 0.5 else -1), "random draw"

    def _wavefront_heading(self, obs: Observation) -> np.ndarray | None:
        """Unit direction in which the optimistic shortest path to the goal leaves the robot (or None).

        Dijkstra (8-neighbour) from the goal on a ``wavefront_cell_m`` grid over the known map: a cell is
        blocked when a known obstacle cell lies within the robot radius of its centre (plus half a
        cell); unknown space counts as free. The path from the robot is walked ``wavefront_look_m``
        along its predecessors and the direction to that point returned.
        """
        p = self.params
        grid = obs.grid
        x, y = _xy(obs.position)
        gx, gy = float(self.task.goal[0]), float(self.task.goal[1])
        xmin, ymin, xmax, ymax = self.task.bounds
        c = p.wavefront_cell_m
        nx, ny = max(1, math.ceil((xmax - xmin) / c - 1e-9)), max(1, math.ceil((ymax - ymin) / c - 1e-9))
        blocked = np.zeros((ny, nx), dtype=bool)
        if grid.n_occupied:
            free_fine = ~grid.occ
            dist = ndimage.distance_transform_edt(free_fine) * grid.cell_m  # to the nearest known cell centre
            xs = xmin + (np.arange(nx) + 0.5) * c
            ys = ymin + (np.arange(ny) + 0.5) * c
            ix = np.clip(((xs - grid.x0) / grid.cell_m).astype(int), 0, grid.nx - 1)
            iy = np.clip(((ys - grid.y0) / grid.cell_m).astype(int), 0, grid.ny - 1)
            blocked = dist[np.ix_(iy, ix)] < self.task.robot_radius_m + 0.5 * grid.cell_m

        def cell(px: float, py: float) -> tuple[int, int]:
            return (min(ny - 1, max(0, int((py - ymin) / c))), min(nx - 1, max(0, int((px - xmin) / c))))
        g_cell, r_cell = cell(gx, gy), cell(x, y)
        blocked[g_cell] = False
        blocked[r_cell] = False
        free = ~blocked
        idx = -np.ones((ny, nx), dtype=np.int64)
        n = int(free.sum())
        idx[free] = np.arange(n)
        rows, cols, wts = [], [], []
        for dy, dx, w in ((0, 1, 1.0), (1, 0, 1.0), (1, 1, math.sqrt(2)), (1, -1, math.sqrt(2))):
            ia = idx[0:ny - dy, max(0, -dx):nx - max(0, dx)]
            ib = idx[dy:ny, max(0, dx):nx + min(0, dx)]
            ok = (ia >= 0) & (ib >= 0)
            rows.append(ia[ok])
            cols.append(ib[ok])
            wts.append(np.full(int(ok.sum()), w * c))
        graph = csr_matrix((np.concatenate(wts), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n))
        dist_g, pred = dijkstra(graph, directed=False, indices=int(idx[g_cell]), return_predecessors=True)
        k = int(idx[r_cell])
        if not math.isfinite(float(dist_g[k])):
            return None
        cy, cx = np.nonzero(free)
        walked = 0.0
        px, py = x, y
        while walked < p.wavefront_look_m:
            j = int(pred[k])
            if j < 0:
                break
            qx, qy = xmin + (cx[j] + 0.5) * c, ymin + (cy[j] + 0.5) * c
            walked = math.hypot(qx - x, qy - y)
            px, py, k = qx, qy, j
        vx, vy = px - x, py - y
        nv = math.hypot(vx, vy)
        if nv < 0.5 * c:
            return None
        return np.array([vx / nv, vy / nv])

    def _endpoint_costs(self, obs: Observation) -> tuple[float, float] | None:
        """Tangent Bug's heuristic for each turning direction (+1, -1): ``|x - O| + |O - goal|``.

        ``O`` is the end of the obstacle contour that blocks the ray toward the goal, found by sweeping
        the scan from that ray, clockwise for ``+1`` (the obstacle then stays on the robot's left) and
        counter-clockwise for ``-1``, up to the first beam that hits nothing or whose hit point jumps
        more than ``endpoint_jump_m`` from the previous one. ``None`` when the goal ray is not blocked.
        """
        scan = obs.scan
        n = len(scan.angles)
        if n < 3:
            return None
        x, y = _xy(obs.position)
        gx, gy = float(self.task.goal[0]), float(self.task.goal[1])
        phi = math.atan2(gy - y, gx - x)
        diff = np.angle(np.exp(1j * (scan.angles - phi)))
        k0 = int(np.argmin(np.abs(diff)))
        if not scan.hit[k0] or scan.ranges[k0] >= math.hypot(gx - x, gy - y):
            return None
        full = abs(float(np.angle(np.exp(1j * (scan.angles[-1] - scan.angles[0]))))) < 2 * math.pi / n * 1.5
        jump2 = self.params.endpoint_jump_m ** 2
        costs = []
        for step in (-1, +1):  # index step -1: clockwise sweep (direction +1); +1: counter-clockwise (-1)
            k, last, cost = k0, scan.points[k0], math.inf
            for _ in range(n // 2 if full else n):
                j = k + step
                if full:
                    j %= n
                elif j < 0 or j >= n:
                    break
                pt = scan.points[j]
                if not scan.hit[j] or float(np.sum((pt - last) ** 2)) > jump2:
                    cost = math.hypot(float(last[0]) - x, float(last[1]) - y) + \
                        math.hypot(float(last[0]) - gx, float(last[1]) - gy)
                    break
                k, last = j, pt
            costs.append(cost)
        if not all(math.isfinite(c) for c in costs):
            return None
        return costs[0], costs[1]

    def _free_length(self, obs: Observation, length_m: float, clearance_m: float) -> float:
        """Known map: how far (<= ``length_m``) the robot can go straight toward the goal keeping the clearance."""
        x, y = _xy(obs.position)
        gx, gy = float(self.task.goal[0]) - x, float(self.task.goal[1]) - y
        d = math.hypot(gx, gy)
        L = min(d, length_m)
        if L < 1e-9:
            return L
        ux, uy = gx / d, gy / d
        need = self.task.robot_radius_m + clearance_m
        cand = obs.grid.window(x + 0.5 * L * ux, y + 0.5 * L * uy, 0.5 * L + need + obs.grid.cell_m)
        if cand.shape[0] == 0:
            return L
        rx, ry = cand[:, 0] - x, cand[:, 1] - y
        a = rx * ux + ry * uy
        b2 = rx * rx + ry * ry - a * a
        close = b2 < need * need
        if not close.any():
            return L
        half = np.sqrt(need * need - b2[close])
        a = a[close]
        ahead = a + half > 0  # the swept disc meets this cell
        if not ahead.any():
            return L
        return float(min(L, max(0.0, float(np.min(a[ahead] - half[ahead])))))

    def _free_line(self, obs: Observation, length_m: float, clearance_m: float) -> bool:
        """Known map: a straight line toward the goal of length min(d, length_m) keeps the clearance."""
        x, y = _xy(obs.position)
        gx, gy = float(self.task.goal[0]) - x, float(self.task.goal[1]) - y
        d = math.hypot(gx, gy)
        if d < 1e-9:
            return True
        L = min(d, length_m)
        ux, uy = gx / d, gy / d
        need = self.task.robot_radius_m + clearance_m
        cand = obs.grid.window(x + 0.5 * L * ux, y + 0.5 * L * uy, 0.5 * L + need + obs.grid.cell_m)
        if cand.shape[0] == 0:
            return True
        rx, ry = cand[:, 0] - x, cand[:, 1] - y
        s = np.clip(rx * ux + ry * uy, 0.0, L)
        dist = np.hypot(rx - s * ux, ry - s * uy)
        return bool(np.all(dist >= need))

    def _enter_follow(self, obs: Observation, sample: FieldSample, minimum: Minimum | None,
                      events: list[Event]) -> bool:
        x, y = _xy(obs.position)
        self._clear_follow()
        self._tangent = None
        self.follow_dir = 1
        pt = self._followed(obs) if sample.nearest is None else sample.nearest
        if pt is None:
            return False
        direction, why = self._choose_dir(obs, pt, minimum)
        self.mode = "follow"
        self.follow_dir = direction
        self.stuck_point = (x, y)
        self.stuck_distance = self._goal_distance(x, y)
        self.stuck_reach = self.stuck_distance - self._free_length(obs, self.params.leave_look_m,
                                                                   self.params.leave_clearance)
        self.leave_bound = self.stuck_reach if minimum is None else min(self.stuck_reach, minimum.leave_reach)
        self.followed_point = np.array(pt, dtype=float)
        self._stuck_followed = self.followed_point.copy()
        self._tangent = self._tangent_at(x, y, pt, direction)
        self._last_pos = (x, y)
        if minimum is not None:
            minimum.budget_m = minimum.budget_m * 2.0 if minimum.budget_m else self.params.follow_budget_m
            self.budget_m = minimum.budget_m
        else:
            self.budget_m = self.params.follow_budget_m
        self._minimum = minimum
        self._border_reversed = self._on_border(pt)  # following the border from the start: no reversal
        if minimum is not None:
            minimum.next_dir = -direction  # unless this way proves wrong (border), try the other way next
        self._loop_state = 0
        for s in self.sources:
            events.append(Event("source_vanished", obs.step, s.position, f"source {s.ident} dropped: follow mode",
                                (("source", s.ident),)))
        self.sources = []
        self.detector.reset()
        events.append(Event("follow_start", obs.step, (x, y),
                            f"boundary following, {'counter-clockwise' if direction > 0 else 'clockwise'} "
                            f"({why}), stuck {self.stuck_distance:.2f} m from the goal",
                            (("follow_dir", float(direction)),)))
        return True

    def _reverse(self, obs: Observation, why: str, events: list[Event]) -> None:
        self.follow_dir = -self.follow_dir
        if self._tangent is not None:
            self._tangent = -self._tangent
        if self._minimum is not None:
            self._minimum.next_dir = self.follow_dir  # the first way was wrong: keep this one next time
        self._loop_state = -1
        self.detector.reset()
        events.append(Event("follow_reverse", obs.step, _xy(obs.position),
                            f"turning direction reversed ({why})",
                            (("follow_dir", float(self.follow_dir)),)))

    # -- hooks ----------------------------------------------------------------------------------
    def before_sample(self, obs: Observation, events: list[Event]) -> bool:
        changed = super().before_sample(obs, events)
        if self.mode != "follow":
            return changed
        x, y = _xy(obs.position)
        if self._last_pos is not None:
            self.followed_m += math.hypot(x - self._last_pos[0], y - self._last_pos[1])
        self._last_pos = (x, y)
        p = self.params
        dg = self._goal_distance(x, y)
        free = self._free_length(obs, p.leave_look_m, p.leave_clearance) if dg < self.leave_bound + p.leave_look_m \
            else 0.0
        if free >= min(dg, p.leave_free_m) and dg - free < self.leave_bound - p.leave_margin:
            events.append(Event("follow_end", obs.step, (x, y),
                                f"left the boundary {dg:.2f} m from the goal with {free:.2f} m free toward it "
                                f"(stuck at {self.stuck_distance:.2f} m, {self.stuck_reach:.2f} m reachable, "
                                f"leave bound {self.leave_bound:.2f} m)",
                                (("reach_m", dg - free),)))
            m = self._minimum
            if m is not None:
                if p.leave_memory:  # if this leads back here, resume this way and do better than here
                    m.leave_reach = dg - free
                    m.next_dir = self.follow_dir
                else:
                    m.paper_next = True
            self.mode = "descent"
            self._clear_follow()
            self.detector.reset()
            return True
        pt = self._followed(obs)
        if pt is not None:
            self.followed_point = pt
        if self.followed_point is not None:
            self._tangent = self._tangent_at(x, y, self.followed_point, self.follow_dir)
            if p.border_reverse and not self._border_reversed and self._on_border(self.followed_point):
                self._border_reversed = True
                v = self._wavefront_heading(obs) if p.wavefront_cell_m > 0 else None
                if v is None or float(v[0] * self._tangent[0] + v[1] * self._tangent[1]) <= p.wavefront_tie:
                    self._reverse(obs, "the followed obstacle is the world border", events)
                    self._tangent = self._tangent_at(x, y, self.followed_point, self.follow_dir)
        ds = math.hypot(x - self.stuck_point[0], y - self.stuck_point[1])
        looped = False
        if self._loop_state <= 0 and ds <= p.loop_radius:
            self._loop_state = 0
        elif self._loop_state == 0 and ds > 2 * p.loop_radius:
            self._loop_state = 1
        elif self._loop_state == 1 and ds <= p.loop_radius:
            # back at the stuck point along the same wall (not passing it on the opposite wall of a corridor)
            sf, fp = self._stuck_followed, self.followed_point
            looped = sf is None or fp is None or math.hypot(float(fp[0] - sf[0]), float(fp[1] - sf[1])) <= p.loop_radius
        if self.followed_m > self.budget_m or looped:
            why = "came back to the stuck point" if looped else f"followed {self.followed_m:.1f} m"
            if looped and self._minimum is not None:
                self._minimum.leave_reach = math.inf  # went all the way round: the remembered bound was unreachable
            events.append(Event("follow_abort", obs.step, (x, y),
                                f"{why} without meeting the leave condition: back to descent (the next follow "
                                "from this minimum has twice the budget)"))
            self.mode = "descent"
            self._clear_follow()
            self.detector.reset()
            return True
        return changed

    def on_equilibrium(self, obs: Observation, sample: FieldSample, events: list[Event]) -> bool:
        x, y = _xy(obs.position)
        p = self.params
        if self.mode == "follow":  # stalled while following: a paper source pushes it on
            return super().on_equilibrium(obs, sample, events)
        m = self._find_minimum(x, y)
        if m is None:
            m = Minimum(x, y, p.mem_radius)
            self.minima.append(m)
            events.append(Event("minimum_remembered", obs.step, (x, y), f"minimum {len(self.minima) - 1} at "
                                f"({x:.2f}, {y:.2f}), radius {m.radius:g} m", (("radius_m", m.radius),)))
        else:
            m.visits += 1
            m.radius = min(m.radius + p.mem_growth, p.mem_radius_max)
            events.append(Event("minimum_revisited", obs.step, (x, y), f"minimum at ({m.x:.2f}, {m.y:.2f}) visited "
                                f"{m.visits} times, radius {m.radius:g} m",
                                (("radius_m", m.radius), ("visits", float(m.visits)))))
        passage = self._free_line(obs, p.passage_probe_m, p.passage_clearance)
        m.passage = m.passage or passage
        paper_first, m.paper_next = m.paper_next, False
        need = p.passage_follow_after if m.passage else p.follow_after
        if (need and m.visits >= need and not paper_first
                and self._enter_follow(obs, sample, m, events)):
            return True
        return super().on_equilibrium(obs, sample, events)

    # -- the field ------------------------------------------------------------------------------
    def _mem_term(self, x: float, y: float) -> tuple[float, np.ndarray]:
        """Potential and force of the remembered minima's bumps (before the goal scaling)."""
        p = self.params
        u = fx = fy = 0.0
        for m in self.minima:
            dx, dy = x - m.x, y - m.y
            d = math.hypot(dx, dy)
            g = 0.0 if m.passage else p.mem_gain * m.visits
            if d >= m.radius or g <= 0:
                continue
            d_cap = m.radius * (1.0 - p.mem_fmax / g) if g > p.mem_fmax else 0.0
            if d >= d_cap:
                u += g * (m.radius - d) ** 2 / (2 * m.radius)
            else:
                u += g * (m.radius - d_cap) ** 2 / (2 * m.radius) + p.mem_fmax * (d_cap - d)
            if d <= 1e-9:
                continue
            f = min(g * (1.0 - d / m.radius), p.mem_fmax)
            fx += f * dx / d
            fy += f * dy / d
        return u, np.array([fx, fy])

    def _goal_scale(self, x: float, y: float) -> tuple[float, np.ndarray]:
        """``s = min(1, d/r)**2`` and its gradient (zero gradient beyond ``r``)."""
        r = self.params.goal_rep_radius
        if r <= 0:
            return 1.0, np.zeros(2)
        dx, dy = x - float(self.task.goal[0]), y - float(self.task.goal[1])
        d = math.hypot(dx, dy)
        if d >= r:
            return 1.0, np.zeros(2)
        return (d / r) ** 2, np.array([2.0 * dx / (r * r), 2.0 * dy / (r * r)])

    def sample(self, obs: Observation) -> FieldSample:
        base = super().sample(obs)
        p = self.params
        x, y = _xy(obs.position)
        sc, grad_sc = self._goal_scale(x, y)
        # goal-aware repulsion: -grad(s*U) = s*F - U*grad(s)
        f_rep = sc * base.f_rep - base.u_rep * grad_sc
        u_mem, f_mem = self._mem_term(x, y) if p.mem_gain > 0 else (0.0, np.zeros(2))
        f_mem = sc * f_mem - u_mem * grad_sc
        f_hold = np.zeros(2)
        f_vort = np.zeros(2)
        u_hold = 0.0
        f_att = base.f_att
        if self.mode == "follow":
            f_att = base.f_att * p.follow_att_scale
            if self.followed_point is not None:
                fp = self.followed_point
                dx, dy = x - float(fp[0]), y - float(fp[1])
                d = math.hypot(dx, dy) or 1e-9
                c = d - self.task.robot_radius_m
                if c > p.follow_clearance:
                    e = c - p.follow_clearance
                    e_cap = p.follow_hold_fmax / p.follow_hold_gain
                    u_hold = (0.5 * p.follow_hold_gain * e * e if e <= e_cap else
                              0.5 * p.follow_hold_gain * e_cap * e_cap + p.follow_hold_fmax * (e - e_cap))
                    h = min(p.follow_hold_gain * e, p.follow_hold_fmax)
                    f_hold = np.array([-h * dx / d, -h * dy / d])
                t = self._tangent if self._tangent is not None else self._tangent_at(x, y, fp, self.follow_dir)
                f_vort = p.follow_vortex * t
        self._extra_f = (f_mem, f_hold, f_vort)
        att_scale = p.follow_att_scale if self.mode == "follow" else 1.0
        return dataclasses.replace(base, u_att=base.u_att * att_scale, u_rep=sc * base.u_rep,
                                   u_src=base.u_src + sc * u_mem + u_hold, f_att=f_att, f_rep=f_rep,
                                   f_src=base.f_src + f_mem + f_hold + f_vort)

    def act(self, obs: Observation) -> tuple[Command, ControlTrace]:
        cmd, trace = super().act(obs)
        f_mem, f_hold, f_vort = self._extra_f
        extra = {
            "mode": self.mode,
            "minima": tuple((m.x, m.y, m.radius, m.visits) for m in self.minima),
            "follow_dir": self.follow_dir if self.mode == "follow" else 0,
            "stuck_point": self.stuck_point,
            "stuck_distance_m": self.stuck_distance,
            "followed_point": None if self.followed_point is None else _xy(self.followed_point),
            "f_vortex": f_vort, "f_hold": f_hold, "f_mem": f_mem,
            "follow_budget_m": self.budget_m, "followed_m": self.followed_m,
            "leave_bound_m": self.leave_bound,
        }
        viz = Viz(  # drawn by the recorder under /controller/NAME (see ebapf_sim.recording)
            circles=(("minima", tuple((m.x, m.y, m.radius) for m in self.minima)),),
            points=(("stuck_point", () if self.stuck_point is None else (tuple(self.stuck_point),)),
                    ("followed_point", () if extra["followed_point"] is None else (extra["followed_point"],))),
            text=(("mode", self.mode if self.mode != "follow" else
                   f"follow ({'counter-clockwise' if self.follow_dir > 0 else 'clockwise'})"),),
        )
        return cmd, dataclasses.replace(trace, extra=extra, viz=viz)

    def field_image(self, obs: Observation) -> FieldImage:
        """The conservative part of the field used (see the module docstring), at cell centres."""
        p = self.params
        grid = obs.grid
        goal = self.task.goal
        c = grid.cell_m
        empty = OccupancyGrid(self.task.bounds, c)
        att = self.field.image(empty, goal)
        with_src = self.field.image(empty, goal, self.active_sources())
        full = self.field.image(grid, goal, self.active_sources())
        xs = grid.x0 + (np.arange(grid.nx) + 0.5) * c
        ys = grid.y0 + (np.arange(grid.ny) + 0.5) * c
        X, Y = np.meshgrid(xs, ys)

        def f64(img: FieldImage) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            return img.u.astype(float), img.fx.astype(float), img.fy.astype(float)

        ua, fax, fay = f64(att)
        us, fsx, fsy = (a - b for a, b in zip(f64(with_src), (ua, fax, fay), strict=True))
        ur, frx, fry = (a - b for a, b in zip(f64(full), f64(with_src), strict=True))
        # minima bumps
        um = np.zeros_like(X)
        fmx = np.zeros_like(X)
        fmy = np.zeros_like(X)
        for m in self.minima:
            g = 0.0 if m.passage else p.mem_gain * m.visits
            if g <= 0:
                continue
            dx, dy = X - m.x, Y - m.y
            d = np.hypot(dx, dy)
            inside = d < m.radius
            if not inside.any():
                continue
            d_cap = m.radius * (1.0 - p.mem_fmax / g) if g > p.mem_fmax else 0.0
            u1 = np.where(d >= d_cap, g * (m.radius - d) ** 2 / (2 * m.radius),
                          g * (m.radius - d_cap) ** 2 / (2 * m.radius) + p.mem_fmax * (d_cap - d))
            f1 = np.minimum(g * (1.0 - d / m.radius), p.mem_fmax)
            with np.errstate(invalid="ignore", divide="ignore"):
                ex, ey = np.where(d > 0, dx / d, 0.0), np.where(d > 0, dy / d, 0.0)
            um += np.where(inside, u1, 0.0)
            fmx += np.where(inside, f1 * ex, 0.0)
            fmy += np.where(inside, f1 * ey, 0.0)
        # goal-aware scaling of repulsion and bumps: -grad(s*U) = s*F - U*grad(s)
        r = p.goal_rep_radius
        if r > 0:
            gx, gy = X - float(goal[0]), Y - float(goal[1])
            near = np.hypot(gx, gy) < r
            sc = np.where(near, (gx * gx + gy * gy) / (r * r), 1.0)
            sgx = np.where(near, 2.0 * gx / (r * r), 0.0)
            sgy = np.where(near, 2.0 * gy / (r * r), 0.0)
            vr, vfx, vfy = ur + um, frx + fmx, fry + fmy
            u_rm = sc * vr
            f_rmx = sc * vfx - vr * sgx
            f_rmy = sc * vfy - vr * sgy
        else:
            u_rm, f_rmx, f_rmy = ur + um, frx + fmx, fry + fmy
        k = p.follow_att_scale if self.mode == "follow" else 1.0
        u = k * ua + us + u_rm
        fx = k * fax + fsx + f_rmx
        fy = k * fay + fsy + f_rmy
        if self.mode == "follow" and grid.n_occupied:  # hold potential from the known grid's EDT
            _, (iy, ix) = ndimage.distance_transform_edt(~grid.occ, return_indices=True)
            ox, oy = X - (grid.x0 + (ix + 0.5) * c), Y - (grid.y0 + (iy + 0.5) * c)
            dist = np.hypot(ox, oy)
            cl = dist - self.task.robot_radius_m
            e = np.maximum(cl - p.follow_clearance, 0.0)
            g, fmax = p.follow_hold_gain, p.follow_hold_fmax
            e_cap = fmax / g
            uh = np.where(e <= e_cap, 0.5 * g * e * e, 0.5 * g * e_cap * e_cap + fmax * (e - e_cap))
            fh = np.minimum(g * e, fmax)
            far = cl > p.follow_range  # beyond the search range nothing is followed
            uh = np.where(far, 0.0, uh)
            fh = np.where(far, 0.0, fh)
            with np.errstate(invalid="ignore", divide="ignore"):
                ex, ey = np.where(dist > 0, ox / dist, 0.0), np.where(dist > 0, oy / dist, 0.0)
            u += uh
            fx -= fh * ex
            fy -= fh * ey
        return FieldImage(u=u.astype(np.float32), fx=fx.astype(np.float32), fy=fy.astype(np.float32),
                          x0=full.x0, y0=full.y0, cell_m=full.cell_m)


class EbapfMemController(EbapfPlusController):
    """The same controller under its descriptive name (memory + boundary-following EB-APF)."""

    name = "ebapf_mem"
