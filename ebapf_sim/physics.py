"""The rigid-body world: the only module that imports pymunk.

Static obstacles are chains of zero-radius segments along every ring of each polygon, its outer
ring and each hole (``WorldSpec.edges``), so concave polygons and walled rooms behave exactly as
drawn (pymunk's ``Poly`` would take their convex hull and fill the holes), plus the four border
walls. Each robot is a dynamic disc with infinite moment (it does not spin), no gravity, no damping.
Movers are kinematic bodies (a circle, or a chain of segments around a polygon) whose velocity is set
once per control step so that they reach their path position at the end of the step exactly (they are
snapped there), i.e. they move along the chord between two control instants.
One control step is ``substeps`` fixed pymunk steps; the controllers' forces are applied on every
substep and each robot's velocity is clamped to its ``max_speed`` after each substep, so that it
moves far less than its radius per substep and can never tunnel through a wall.

Contacts are counted per robot and per kind of thing touched (``static``, ``mover``, ``robot``): a
contact is the start of touching something of that kind after touching nothing of it.

The per-step calls (set a force, step the space, read and clamp a velocity, read a position, the
nearest-shape query) go straight to Chipmunk's C functions through pymunk's own cffi binding
(``pymunk._chipmunk_cffi``), exactly as pymunk's ``Body``/``Space`` methods call them, minus their
Python wrappers (a ``Vec2d`` per read, an attribute hook per write, the step's bookkeeping for
shapes added or removed inside callbacks, which ours never do): the same C calls in the same order,
so the same trajectories bit for bit, at a fifth of the cost (``tools/bench_step.py``). Everything
else (building the space, collision callbacks, the ray oracle) uses pymunk's public API.
"""

from __future__ import annotations

import math

import numpy as np
import pymunk
from pymunk._chipmunk_cffi import ffi as _ffi
from pymunk._chipmunk_cffi import lib as _cp

from ebapf_sim.moving import MoverTrack
from ebapf_sim.world import WorldSpec

ROBOT_CATEGORY = 0b01
OBSTACLE_CATEGORY = 0b10
_ROBOT_TYPE = 1
_OBSTACLE_TYPE = 2
_MOVER_TYPE = 3
CONTACT_KINDS = ("static", "mover", "robot")
_KIND_OF_TYPE = {_OBSTACLE_TYPE: 0, _MOVER_TYPE: 1, _ROBOT_TYPE: 2}


class Simulation:
    """A pymunk space holding the world's static geometry, its movers and its robots.

    Robot ``k`` is ``world.agents[k]``; the single-robot accessors (``position``, ``velocity``,
    ``contacts``, ``clearance()``) are robot 0's.
    """

    def __init__(self, world: WorldSpec, *, dt: float, substeps: int):
        self.world = world
        self.substeps = int(substeps)
        self.dt = float(dt)
        self.h = dt / self.substeps
        self.check_step(world, dt=dt, substeps=substeps)
        self.space = pymunk.Space()
        self.space.gravity = (0.0, 0.0)
        self.space.damping = 1.0
        static = self.space.static_body
        shapes = [_segment(static, a, b, _OBSTACLE_TYPE) for a, b in world.edges()]
        self.space.add(*shapes)
        self.time_s = 0.0
        self.steps = 0  # control steps taken: the clock is steps * dt (no drift from summing dt)
        self._mover_bodies: list[pymunk.Body] = []
        self.track = MoverTrack(world)
        self._mover_pos = self.track.positions(0.0)
        for mover, at in zip(world.movers, self._mover_pos, strict=True):
            body = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
            body.position = (float(at[0]), float(at[1]))
            if mover.kind == "circle":
                parts = [pymunk.Circle(body, mover.radius_m)]
                parts[0].collision_type = _MOVER_TYPE
                parts[0].friction = parts[0].elasticity = 0.0
                parts[0].filter = pymunk.ShapeFilter(categories=OBSTACLE_CATEGORY)
            else:
                ring = np.asarray(mover.vertices, dtype=float)
                parts = [_segment(body, a, b, _MOVER_TYPE)
                         for a, b in zip(ring, np.roll(ring, -1, axis=0), strict=True)]
            self.space.add(body, *parts)
            self._mover_bodies.append(body)
        self.bodies: list[pymunk.Body] = []
        self.shapes: list[pymunk.Circle] = []
        self._robot_of: dict[pymunk.Shape, int] = {}
        for k, agent in enumerate(world.agents):
            r = agent.robot
            body = pymunk.Body(r.mass_kg, math.inf)
            body.position = (float(r.start[0]), float(r.start[1]))
            shape = pymunk.Circle(body, r.radius_m)
            shape.friction = 0.0
            shape.elasticity = 0.0
            shape.collision_type = _ROBOT_TYPE
            shape.filter = pymunk.ShapeFilter(group=k + 1, categories=ROBOT_CATEGORY)
            self.space.add(body, shape)
            self.bodies.append(body)
            self.shapes.append(shape)
            self._robot_of[shape] = k
        self.body, self.shape = self.bodies[0], self.shapes[0]
        n = len(self.bodies)
        self._vmax = [a.robot.max_speed_mps for a in world.agents]
        self._max_f = [a.robot.max_force_n for a in world.agents]
        self._radius = [a.robot.radius_m for a in world.agents]
        self.contacts_by_kind = np.zeros((n, 3), dtype=np.int64)
        self._contacts = [0] * n  # each robot's contacts of every kind (read every step: a plain int)
        self._touching_kind = np.zeros((n, 3), dtype=np.int64)
        self.closing: dict[int, tuple[float, float]] = {}
        """Per robot, at its last contact with a mover or a robot: ``(robot's, other's)`` speed towards the
        other along the contact normal (m/s): a person walking into a waiting robot is ``(0, v)``."""

        def begin(arbiter, space, data) -> None:
            self._touch(arbiter, +1)

        def separate(arbiter, space, data) -> None:
            self._touch(arbiter, -1)

        for other in (_OBSTACLE_TYPE, _MOVER_TYPE, _ROBOT_TYPE):
            self.space.on_collision(_ROBOT_TYPE, other, begin=begin, separate=separate)
        self._query_filters = [pymunk.ShapeFilter(group=k + 1) for k in range(n)]
        self._solo = n == 1 and not self._mover_bodies
        # each robot's last clearance query: (x, y, reach, distance), or None
        self._near: list[tuple[float, float, float, float] | None] = [None] * n
        # the C handles of the per-step calls (see the module docstring)
        self._c_space = self.space._space
        self._c_bodies = [b._body for b in self.bodies]
        self._c_movers = [b._body for b in self._mover_bodies]
        self._c_info = _ffi.new("cpPointQueryInfo *")

    def _touch(self, arbiter, delta: int) -> None:
        a, b = arbiter.shapes
        for me, other in ((a, b), (b, a)):
            k = self._robot_of.get(me)
            if k is None:
                continue
            kind = _KIND_OF_TYPE[other.collision_type]
            before = self._touching_kind[k, kind]
            now = max(0, before + delta)
            self._touching_kind[k, kind] = now
            if before == 0 and now == 1:
                self.contacts_by_kind[k, kind] += 1
                self._contacts[k] += 1
                if kind:  # a mover or a robot: who was closing in on whom, along the contact normal
                    self.closing[k] = _closing_speeds(me, other, arbiter)

    @staticmethod
    def check_step(world: WorldSpec, *, dt: float, substeps: int) -> None:
        """Raise ``ValueError`` if a robot could move more than its radius in one substep."""
        for agent in world.agents:
            if agent.robot.max_speed_mps * dt / int(substeps) >= agent.robot.radius_m:
                raise ValueError("dt_s/substeps too large: the robot could move more than its radius per substep")

    @property
    def contacts(self) -> int:
        """Robot 0's contacts, of every kind."""
        return self._contacts[0]

    def robot_contacts(self, k: int) -> int:
        """Robot ``k``'s contacts, of every kind."""
        return self._contacts[k]

    @property
    def position(self) -> np.ndarray:
        return self.robot_position(0)

    @property
    def velocity(self) -> np.ndarray:
        return self.robot_velocity(0)

    def robot_position(self, k: int) -> np.ndarray:
        p = _cp.cpBodyGetPosition(self._c_bodies[k])
        return np.array([p.x, p.y])

    def robot_velocity(self, k: int) -> np.ndarray:
        v = _cp.cpBodyGetVelocity(self._c_bodies[k])
        return np.array([v.x, v.y])

    def mover_positions(self) -> np.ndarray:
        """``(M, 2)`` reference points of the movers now (exactly their path positions at :attr:`time_s`)."""
        return self._mover_pos.copy()

    def step(self, force: np.ndarray) -> None:
        """Advance one control period with ``force`` (N, world frame): ``(2,)`` for robot 0 alone, or
        ``(robots, 2)``; each robot's force is clipped to its ``max_force``."""
        if self._solo and len(force) == 2:  # one robot and nothing moving: the common case, in a few calls
            self._step_one(float(force[0]), float(force[1]))
            return
        forces = np.asarray(force, dtype=float).reshape(-1, 2)
        clipped = []
        for k in range(forces.shape[0]):
            clipped.append(clip_force(float(forces[k, 0]), float(forces[k, 1]), self._max_f[k]))
        t_next = (self.steps + 1) * self.dt
        targets = self.track.positions(t_next)
        if self._c_movers:
            vel = ((targets - self._mover_pos) / self.dt).tolist()
            for body, v in zip(self._c_movers, vel, strict=True):
                _cp.cpBodySetVelocity(body, (v[0], v[1]))
        space, h = self._c_space, self.h
        pairs = list(zip(self._c_bodies, clipped, self._vmax, strict=True))
        for _ in range(self.substeps):
            for body, f, _vm in pairs:
                _cp.cpBodySetForce(body, f)
            _cp.cpSpaceStep(space, h)
            for body, _f, vmax in pairs:
                _bound_speed(body, vmax)
        for body, target in zip(self._c_movers, targets.tolist(), strict=True):
            _cp.cpBodySetPosition(body, (target[0], target[1]))
        self._mover_pos = targets
        self.time_s = t_next
        self.steps += 1

    def _step_one(self, fx: float, fy: float) -> None:
        """:meth:`step` for a lone robot in a static world (the same operations, without the bookkeeping)."""
        f = clip_force(fx, fy, self._max_f[0])
        body, space, h, vmax = self._c_bodies[0], self._c_space, self.h, self._vmax[0]
        for _ in range(self.substeps):
            _cp.cpBodySetForce(body, f)
            _cp.cpSpaceStep(space, h)
            _bound_speed(body, vmax)
        self.steps += 1
        self.time_s = self.steps * self.dt

    def touching_kinds(self, k: int) -> tuple[str, ...]:
        """The kinds of thing (:data:`CONTACT_KINDS`) robot ``k`` touches right now."""
        return tuple(CONTACT_KINDS[i] for i in np.flatnonzero(self._touching_kind[k]))

    @property
    def touching(self) -> bool:
        """Whether robot 0 is in contact with anything right now."""
        return bool(self._touching_kind[0].any())

    def clearance(self, max_distance: float = 5.0, k: int = 0) -> float:
        """True distance from robot ``k``'s disc to the nearest obstacle, wall, mover or other robot
        (negative if overlapping).

        The query first looks only as far as the last answer plus the distance the robot moved since:
        a shape found within that radius is the nearest one overall (whatever else moved, the query
        returns the nearest within its radius); only when none is found there is the whole
        ``max_distance`` searched. The query's region is most of its cost.
        """
        p = _cp.cpBodyGetPosition(self._c_bodies[k])
        x, y = p.x, p.y
        flt = self._query_filters[k]
        q = self._near[k]
        found = False
        if q is not None and q[2] == max_distance:
            r = q[3] + math.hypot(x - q[0], y - q[1]) + 1e-6
            if r < max_distance:
                found = self._nearest_shape(x, y, r, flt)
        if not found and not self._nearest_shape(x, y, max_distance, flt):
            self._near[k] = None
            return max_distance
        d = self._c_info.distance
        self._near[k] = (x, y, max_distance, d)
        return d - self._radius[k]

    def _nearest_shape(self, x: float, y: float, reach: float, flt: pymunk.ShapeFilter) -> bool:
        """``Space.point_query_nearest`` in C: whether a shape lies within ``reach``; its distance is
        left in ``self._c_info``."""
        return bool(_cp.cpSpacePointQueryNearest(self._c_space, (x, y), reach, flt, self._c_info))

    def raycast(self, origin: np.ndarray, end: np.ndarray, k: int = 0) -> tuple[float, np.ndarray] | None:
        """First hit of anything but robot ``k`` on the segment ``origin -> end`` (a pymunk oracle for the
        sensor: walls, movers and the other robots)."""
        info = self.space.segment_query_first((float(origin[0]), float(origin[1])),
                                              (float(end[0]), float(end[1])), 0.0, self._query_filters[k])
        if info is None:
            return None
        pt = np.array([info.point.x, info.point.y])
        return float(np.hypot(*(pt - origin))), pt


def _bound_speed(body, vmax: float) -> None:
    """Scale the velocity of ``body`` (a C handle) down to ``vmax`` if it is faster (as pymunk's
    ``body.velocity = v * (vmax / v.length)``, the same floating-point operations)."""
    v = _cp.cpBodyGetVelocity(body)
    vx, vy = v.x, v.y
    if vx * vx + vy * vy > vmax * vmax:
        k = vmax / math.sqrt(vx**2 + vy**2)
        _cp.cpBodySetVelocity(body, (vx * k, vy * k))


def _segment(body: pymunk.Body, a, b, collision_type: int) -> pymunk.Segment:
    seg = pymunk.Segment(body, (float(a[0]), float(a[1])), (float(b[0]), float(b[1])), 0.0)
    seg.friction = 0.0
    seg.elasticity = 0.0
    seg.collision_type = collision_type
    seg.filter = pymunk.ShapeFilter(categories=OBSTACLE_CATEGORY)
    return seg


def _closing_speeds(me: pymunk.Shape, other: pymunk.Shape, arbiter) -> tuple[float, float]:
    """``(me towards other, other towards me)`` speeds (m/s) along the normal from my centre to the contact."""
    pts = arbiter.contact_point_set.points
    c = me.body.position
    p = pts[0].point_a if pts else other.body.position
    nx, ny = p.x - c.x, p.y - c.y
    d = math.hypot(nx, ny)
    if d == 0.0:
        return 0.0, 0.0
    nx, ny = nx / d, ny / d
    vm, vo = me.body.velocity, other.body.velocity
    return vm.x * nx + vm.y * ny, -(vo.x * nx + vo.y * ny)


def clip_force(fx: float, fy: float, cap: float) -> tuple[float, float]:
    """``(fx, fy)`` scaled down to magnitude ``cap`` if it is larger; finite for any finite force.

    Raises ``ValueError`` for a force that is not finite (a NaN command must not reach the physics).
    """
    if not (math.isfinite(fx) and math.isfinite(fy)):
        raise ValueError(f"force ({fx}, {fy}) N is not finite")
    n = math.hypot(fx, fy)
    if n <= cap:
        return fx, fy
    cx, cy = fx * cap / n, fy * cap / n
    if not (math.isfinite(cx) and math.isfinite(cy)):  # |F| near the float limit: inf / inf would be NaN
        m = max(abs(fx), abs(fy))
        ux, uy = fx / m, fy / m
        k = cap / math.hypot(ux, uy)
        cx, cy = ux * k, uy * k
    return cx, cy
