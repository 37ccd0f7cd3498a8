"""Frozen world records and the geometry queries on them.

A world is a rectangle (whose border is a wall), polygonal obstacles (possibly concave, never
convex-hulled, possibly with holes), a robot start and a goal, or several robots each with its own
goal (:class:`AgentSpec`), and moving obstacles that translate along paths (:class:`MoverSpec`).
Obstacle rings follow one orientation rule: the material is on the left, so an outer ring runs
counter-clockwise and a hole runs clockwise. Build a validated :class:`WorldSpec` with
:func:`ebapf_sim.world.load_world`, :func:`ebapf_sim.world.world_from_dict` or
:func:`ebapf_sim.world.import_map`. Nothing here imports pymunk or rerun.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass

import numpy as np
import shapely

CIRCLE_SEGMENTS = 32
"""Number of vertices of the regular polygon a ``circle`` obstacle becomes."""

MAP_SUFFIXES = {".map": "MovingAI", ".yaml": "ROS", ".yml": "ROS"}
"""File suffixes read as grid maps, and their kind."""

EPS_M = 1e-9
"""Slack (m) for "on the border" / "just touching" comparisons."""

Ring = tuple[tuple[float, float], ...]


class WorldError(ValueError):
    """A malformed world file, world dict or map file.

    Attributes:
        source: file path (or ``"<memory>"``) the world came from.
        key: dotted key path of the offending value (``robot.start``, ``obstacles[2].holes[0]``), or
            ``file`` / ``toml`` / ``line 7`` for problems with the file itself.
        message: what is wrong, one line.
    """

    def __init__(self, source: str, key: str, message: str):
        super().__init__(source, key, message)
        self.source = source
        self.key = key
        self.message = " ".join(message.splitlines())

    def __str__(self) -> str:
        return f"{self.source}: {self.key}: {self.message}"


@dataclass(frozen=True, slots=True, kw_only=True)
class RobotSpec:
    """The circular robot: start position (m), size, mass (kg), limits and initial heading (deg)."""

    start: tuple[float, float]
    radius_m: float = 0.25
    mass_kg: float = 1.0
    max_speed_mps: float = 1.0
    max_force_n: float = 10.0
    heading_deg: float = 0.0


@dataclass(frozen=True, slots=True, kw_only=True)
class SensorSpec:
    """The range sensor: number of rays, range (m), field of view (deg) and range noise (m)."""

    rays: int = 36
    range_m: float = 3.0
    fov_deg: float = 360.0
    noise_std_m: float = 0.0


@dataclass(frozen=True, slots=True, kw_only=True)
class GoalSpec:
    """The goal position (m) and how close the robot centre must get to it (m)."""

    position: tuple[float, float]
    tolerance_m: float = 0.3


@dataclass(frozen=True, slots=True, kw_only=True)
class ObstacleSpec:
    """A polygon, possibly concave, possibly with holes.

    ``vertices`` is the outer ring, counter-clockwise; each of ``holes`` is a ring strictly inside it,
    clockwise (the material is on the left of every ring). Rings are not closed (the first vertex is
    not repeated). A hole is free space: a room enclosed by a wall region. ``kind`` is ``"circle"``
    for the regular polygon made from a ``circle`` shorthand, else ``"polygon"``.
    """

    vertices: Ring
    holes: tuple[Ring, ...] = ()
    kind: str = "polygon"

    @property
    def rings(self) -> tuple[Ring, ...]:
        """The outer ring, then the holes."""
        return (self.vertices, *self.holes)

    def polygon(self) -> shapely.Polygon:
        """The obstacle as a shapely polygon (with its holes as interiors)."""
        return shapely.Polygon(self.vertices, self.holes)


@dataclass(frozen=True, slots=True, kw_only=True)
class MoverSpec:
    """A moving obstacle: a rigid shape that translates (never rotates) along a polyline path.

    The shape is a circle of ``radius_m`` (``vertices`` empty) or a simple polygon whose ``vertices``
    (CCW, not closed) are given *relative to its reference point*, the polygon's centroid; a circle's
    reference point is its centre. At time ``t`` the reference point is at arc length
    ``start_offset_m + speed_mps * t`` along ``path``, folded back and forth for ``mode = "bounce"``
    (reverse at either end) or wrapped for ``mode = "loop"`` (the path is closed back to its first point).
    """

    path: tuple[tuple[float, float], ...]
    speed_mps: float
    mode: str = "bounce"
    start_offset_m: float = 0.0
    radius_m: float = 0.0
    vertices: Ring = ()

    @property
    def kind(self) -> str:
        return "circle" if self.radius_m > 0.0 else "polygon"

    @property
    def waypoints(self) -> tuple[tuple[float, float], ...]:
        """The path the reference point follows, closed back to its start for ``loop``."""
        return (*self.path, self.path[0]) if self.mode == "loop" else self.path

    @property
    def length_m(self) -> float:
        """Length of :attr:`waypoints` (m)."""
        return _path_geometry(self.waypoints)[1][-1]

    def arc(self, t_s: float) -> float:
        """Arc length of the reference point along :attr:`waypoints` at time ``t_s``."""
        length = self.length_m
        s = self.start_offset_m + self.speed_mps * t_s
        if length <= 0.0:
            return 0.0
        if self.mode == "loop":
            return s % length
        s %= 2.0 * length
        return 2.0 * length - s if s > length else s

    def position(self, t_s: float) -> tuple[float, float]:
        """The reference point at time ``t_s`` (s)."""
        pts, cum = _path_geometry(self.waypoints)
        s = self.arc(t_s)
        i = min(max(_bisect(cum, s) - 1, 0), len(pts) - 2)
        seg = cum[i + 1] - cum[i]
        u = 0.0 if seg <= 0.0 else (s - cum[i]) / seg
        (ax, ay), (bx, by) = pts[i], pts[i + 1]
        return ax + u * (bx - ax), ay + u * (by - ay)

    def outline(self, at: tuple[float, float]) -> np.ndarray:
        """The shape's boundary with its reference point at ``at``: ``(K, 2)`` vertices (a circle as
        :data:`CIRCLE_SEGMENTS` points)."""
        if self.kind == "circle":
            a = 2.0 * np.pi * np.arange(CIRCLE_SEGMENTS) / CIRCLE_SEGMENTS
            return np.column_stack([at[0] + self.radius_m * np.cos(a), at[1] + self.radius_m * np.sin(a)])
        return np.asarray(self.vertices, dtype=float) + np.asarray(at, dtype=float)

    def polygon(self, at: tuple[float, float]) -> shapely.Polygon:
        """The shape as a shapely polygon (a circle buffered exactly enough for overlap checks)."""
        if self.kind == "circle":
            return shapely.Point(at).buffer(self.radius_m, quad_segs=64)
        return shapely.Polygon(self.outline(at))

    def distance(self, point: tuple[float, float], t_s: float) -> float:
        """Exact distance (m) from ``point`` to the shape at time ``t_s``; 0 on or inside it."""
        at = self.position(t_s)
        if self.kind == "circle":
            return max(0.0, math.hypot(point[0] - at[0], point[1] - at[1]) - self.radius_m)
        return float(self.polygon(at).distance(shapely.Point(point)))

    @property
    def extent_m(self) -> float:
        """Largest distance from the reference point to the shape's boundary."""
        if self.kind == "circle":
            return self.radius_m
        return float(np.max(np.hypot(*np.asarray(self.vertices, dtype=float).T)))


@functools.lru_cache(maxsize=256)
def _path_geometry(points: tuple[tuple[float, float], ...]) -> tuple[tuple[tuple[float, float], ...],
                                                                      tuple[float, ...]]:
    cum = [0.0]
    for (ax, ay), (bx, by) in zip(points[:-1], points[1:], strict=True):
        cum.append(cum[-1] + math.hypot(bx - ax, by - ay))
    return points, tuple(cum)


def _bisect(cum: tuple[float, ...], s: float) -> int:
    """Index of the first cumulative length > ``s``."""
    lo, hi = 0, len(cum)
    while lo < hi:
        mid = (lo + hi) // 2
        if cum[mid] <= s:
            lo = mid + 1
        else:
            hi = mid
    return lo


@dataclass(frozen=True, slots=True, kw_only=True)
class AgentSpec:
    """One robot of a ``[[robots]]`` world: its body, its goal and, optionally, its own controller name."""

    robot: RobotSpec
    goal: GoalSpec
    controller: str | None = None


@dataclass(frozen=True, slots=True, kw_only=True)
class WorldSpec:
    """A validated scenario.

    ``bounds`` is ``(xmin, ymin, xmax, ymax)`` in metres; ``controller`` holds the optional
    ``[controller]`` overrides as sorted ``(name, value)`` pairs. ``robots`` is empty for a world with
    one ``[robot]`` + ``[goal]``; a ``[[robots]]`` world lists them there, and ``robot``/``goal`` are
    its first robot's (so code that handles one robot still reads a fleet's first). :attr:`agents`
    gives every robot either way.
    """

    name: str
    description: str = ""
    bounds: tuple[float, float, float, float]
    robot: RobotSpec
    sensor: SensorSpec = SensorSpec()
    goal: GoalSpec
    obstacles: tuple[ObstacleSpec, ...] = ()
    controller: tuple[tuple[str, float | int | str | bool], ...] = ()
    movers: tuple[MoverSpec, ...] = ()
    robots: tuple[AgentSpec, ...] = ()
    source: str = "<memory>"

    @property
    def agents(self) -> tuple[AgentSpec, ...]:
        """Every robot with its goal: the ``[[robots]]`` list, or the one ``[robot]`` + ``[goal]``."""
        return self.robots or (AgentSpec(robot=self.robot, goal=self.goal),)

    @property
    def multi_robot(self) -> bool:
        """Whether the world was written with ``[[robots]]`` (results and recordings then list robots)."""
        return bool(self.robots)

    @property
    def dynamic(self) -> bool:
        """Whether anything but the robot under test moves (movers, or other robots)."""
        return bool(self.movers) or len(self.agents) > 1

    @property
    def width(self) -> float:
        """Extent of the bounds along x (m)."""
        return self.bounds[2] - self.bounds[0]

    @property
    def height(self) -> float:
        """Extent of the bounds along y (m)."""
        return self.bounds[3] - self.bounds[1]

    def edges(self) -> np.ndarray:
        """All wall segments.

        Returns:
            float64 array of shape ``(E, 2, 2)``: every obstacle's edges ``a -> b`` in file order (its
            outer ring, then each hole, every ring closed), then the 4 border edges (bottom, right,
            top, left; CCW).
        """
        return _geometry(self)[0].copy()

    def obstacle_polygons(self) -> list[shapely.Polygon]:
        """The obstacles as shapely polygons (holes as interiors), in file order."""
        return [o.polygon() for o in self.obstacles]

    def free_bounds(self) -> tuple[float, float, float, float]:
        """``(xmin, ymin, xmax, ymax)`` of the free space: the bounds, unless obstacles fill their edges
        (a ROS map's unknown border, say)."""
        free = shapely.box(*self.bounds)
        if self.obstacles:
            free = free.difference(shapely.union_all(self.obstacle_polygons()))
        return self.bounds if free.is_empty else tuple(float(v) for v in free.bounds)

    def clearance(self, point: tuple[float, float] | np.ndarray) -> float:
        """Free distance between a robot disc centred at ``point`` and the nearest wall.

        Args:
            point: robot centre ``(x, y)`` in metres.

        Returns:
            Distance to the nearest obstacle ring or border minus the robot radius; a point inside
            an obstacle's material or outside the bounds gets ``-(distance + radius)``. A point in a
            hole is in free space.
        """
        dist, _, _, inside = distances(self, point)
        blocked = bool(inside.any()) or not in_bounds(self.bounds, point)
        radius = self.robot.radius_m
        return -(dist + radius) if blocked else dist - radius

    def solo(self, k: int = 0) -> WorldSpec:
        """The static world of robot ``k``'s task alone: no movers, no other robots (what the optimal
        path is computed in)."""
        if not self.dynamic:
            return self
        agent = self.agents[k]
        return dataclasses.replace(self, robot=agent.robot, goal=agent.goal, robots=(), movers=())

    def controller_params(self) -> dict[str, float | int | str | bool]:
        """The ``[controller]`` overrides as a fresh dict."""
        return dict(self.controller)

    def to_toml(self) -> str:
        """The world file that reads back to an equal spec (bar ``source``); see :func:`ebapf_sim.world.to_toml`."""
        from ebapf_sim.world.toml import to_toml

        return to_toml(self)


def in_bounds(bounds, point) -> bool:
    """Whether ``point`` lies in the closed ``bounds`` box (with :data:`EPS_M` slack)."""
    x, y = float(point[0]), float(point[1])
    return (bounds[0] - EPS_M <= x <= bounds[2] + EPS_M) and (bounds[1] - EPS_M <= y <= bounds[3] + EPS_M)


@functools.lru_cache(maxsize=64)
def _geometry(world: WorldSpec) -> tuple[np.ndarray, np.ndarray]:
    """Edges ``(E, 2, 2)`` and, per edge, the index of its obstacle (-1 for the border)."""
    xmin, ymin, xmax, ymax = world.bounds
    corners = np.array([[xmin, ymin], [xmax, ymin], [xmax, ymax], [xmin, ymax]], dtype=float)
    rings = [np.asarray(ring, dtype=float) for o in world.obstacles for ring in o.rings] + [corners]
    owners = [i for i, o in enumerate(world.obstacles) for _ in o.rings] + [-1]
    edges = np.concatenate([np.stack([r, np.roll(r, -1, axis=0)], axis=1) for r in rings])
    owner = np.concatenate([np.full(len(r), i) for i, r in zip(owners, rings, strict=True)])
    edges.setflags(write=False)
    owner.setflags(write=False)
    return edges, owner


def distances(world: WorldSpec, point) -> tuple[float, float, np.ndarray, np.ndarray]:
    """Distances from ``point``.

    Returns:
        ``(nearest, border, per_obstacle, inside)``: distance to the nearest edge; to the border,
        signed (< 0 outside the bounds); per obstacle, to its nearest ring; and per obstacle whether
        the point is in its material (even-odd crossing test over all its rings, so a point in a
        hole is outside).
    """
    edges, owner = _geometry(world)
    p = np.asarray(point, dtype=float)
    a, b = edges[:, 0], edges[:, 1]
    ab = b - a
    length2 = np.maximum(np.einsum("ij,ij->i", ab, ab), np.finfo(float).tiny)  # no 0/0 on degenerate edges
    t = np.clip(np.einsum("ij,ij->i", p - a, ab) / length2, 0.0, 1.0)
    dist = np.linalg.norm(a + t[:, None] * ab - p, axis=1)
    n = len(world.obstacles)
    obstacle_dist = np.full(n, np.inf)
    np.minimum.at(obstacle_dist, owner[:-4], dist[:-4])
    straddles = (a[:, 1] > p[1]) != (b[:, 1] > p[1])
    with np.errstate(divide="ignore", invalid="ignore"):
        x_cross = a[:, 0] + (p[1] - a[:, 1]) * ab[:, 0] / ab[:, 1]
    crossings = straddles & (p[0] < x_cross)
    inside = np.bincount(owner[:-4][crossings[:-4]], minlength=n) % 2 == 1
    xmin, ymin, xmax, ymax = world.bounds
    border = float(min(p[0] - xmin, xmax - p[0], p[1] - ymin, ymax - p[1]))
    return float(dist.min()), border, obstacle_dist, inside
