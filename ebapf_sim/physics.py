"""The rigid-body world: the only module that imports pymunk.

Static obstacles are chains of zero-radius segments along every ring of each polygon, its outer
ring and each hole (``WorldSpec.edges``), so concave polygons and walled rooms behave exactly as
drawn (pymunk's ``Poly`` would take their convex hull and fill the holes), plus the four border
walls. The robot is a dynamic disc with infinite moment (it does not spin), no gravity, no damping.
One control step is ``substeps`` fixed pymunk steps; the controller's force is applied on every
substep and the velocity is clamped to the robot's ``max_speed`` after each substep, so that it
moves far less than its radius per substep and can never tunnel through a wall.
"""

from __future__ import annotations

import math

import numpy as np
import pymunk

from ebapf_sim.world import WorldSpec

ROBOT_CATEGORY = 0b01
OBSTACLE_CATEGORY = 0b10
_ROBOT_TYPE = 1
_OBSTACLE_TYPE = 2


class Simulation:
    """A pymunk space holding the world's static geometry and the robot."""

    def __init__(self, world: WorldSpec, *, dt: float, substeps: int):
        self.world = world
        self.substeps = int(substeps)
        self.h = dt / self.substeps
        r = world.robot
        self.check_step(world, dt=dt, substeps=substeps)
        self.space = pymunk.Space()
        self.space.gravity = (0.0, 0.0)
        self.space.damping = 1.0
        static = self.space.static_body
        shapes = []
        for a, b in world.edges():
            seg = pymunk.Segment(static, (float(a[0]), float(a[1])), (float(b[0]), float(b[1])), 0.0)
            seg.friction = 0.0
            seg.elasticity = 0.0
            seg.collision_type = _OBSTACLE_TYPE
            seg.filter = pymunk.ShapeFilter(categories=OBSTACLE_CATEGORY)
            shapes.append(seg)
        self.space.add(*shapes)
        self.body = pymunk.Body(r.mass_kg, math.inf)
        self.body.position = (float(r.start[0]), float(r.start[1]))
        self._vmax = r.max_speed_mps
        self.shape = pymunk.Circle(self.body, r.radius_m)
        self.shape.friction = 0.0
        self.shape.elasticity = 0.0
        self.shape.collision_type = _ROBOT_TYPE
        self.shape.filter = pymunk.ShapeFilter(categories=ROBOT_CATEGORY)
        self.space.add(self.body, self.shape)
        self.contacts = 0
        self._touching = 0

        def begin(arbiter, space, data) -> None:
            self._touching += 1
            if self._touching == 1:
                self.contacts += 1

        def separate(arbiter, space, data) -> None:
            self._touching = max(0, self._touching - 1)

        self.space.on_collision(_ROBOT_TYPE, _OBSTACLE_TYPE, begin=begin, separate=separate)
        self._query_filter = pymunk.ShapeFilter(mask=pymunk.ShapeFilter.ALL_MASKS() ^ ROBOT_CATEGORY)
        self._max_f = r.max_force_n
        self._near: tuple[float, float, float, float] | None = None  # last clearance query: x, y, reach, distance

    @staticmethod
    def check_step(world: WorldSpec, *, dt: float, substeps: int) -> None:
        """Raise ``ValueError`` if the robot could move more than its radius in one substep."""
        if world.robot.max_speed_mps * dt / int(substeps) >= world.robot.radius_m:
            raise ValueError("dt_s/substeps too large: the robot could move more than its radius per substep")

    @property
    def position(self) -> np.ndarray:
        p = self.body.position
        return np.array([p.x, p.y])

    @property
    def velocity(self) -> np.ndarray:
        v = self.body.velocity
        return np.array([v.x, v.y])

    def step(self, force: np.ndarray) -> None:
        """Advance one control period with ``force`` (N, world frame), clipped to ``max_force``."""
        fx, fy = float(force[0]), float(force[1])
        n = math.hypot(fx, fy)
        if n > self._max_f:
            fx, fy = fx * self._max_f / n, fy * self._max_f / n
        body, space, h, vmax = self.body, self.space, self.h, self._vmax
        for _ in range(self.substeps):
            body.force = (fx, fy)
            space.step(h)
            v = body.velocity
            if v.x * v.x + v.y * v.y > vmax * vmax:  # speed bound, applied after every substep
                body.velocity = v * (vmax / v.length)

    @property
    def touching(self) -> bool:
        """Whether the robot is in contact with an obstacle right now."""
        return self._touching > 0

    def clearance(self, max_distance: float = 5.0) -> float:
        """True distance from the robot's disc to the nearest obstacle or wall (negative if overlapping).

        The query first looks only as far as the last answer plus the distance moved since (the
        nearest shape, if static, cannot be farther): a nearest shape found within that radius is the
        nearest one overall, whatever moved; only when none is found is the whole ``max_distance``
        searched. A smaller query region is most of the query's cost.
        """
        p = self.body.position
        x, y = p.x, p.y
        q = self._near
        info = None
        if q is not None and q[2] == max_distance:
            r = q[3] + math.hypot(x - q[0], y - q[1]) + 1e-6
            if r < max_distance:
                info = self.space.point_query_nearest((x, y), r, self._query_filter)
        if info is None:
            info = self.space.point_query_nearest((x, y), max_distance, self._query_filter)
        if info is None:
            self._near = None
            return max_distance
        self._near = (x, y, max_distance, info.distance)
        return info.distance - self.world.robot.radius_m

    def raycast(self, origin: np.ndarray, end: np.ndarray) -> tuple[float, np.ndarray] | None:
        """First static hit on the segment ``origin -> end`` (a pymunk oracle for the sensor)."""
        info = self.space.segment_query_first((float(origin[0]), float(origin[1])),
                                              (float(end[0]), float(end[1])), 0.0, self._query_filter)
        if info is None:
            return None
        pt = np.array([info.point.x, info.point.y])
        return float(np.hypot(*(pt - origin))), pt
