"""World files: frozen scenario records and their strict TOML loader.

A world is a rectangle (whose border is a wall), polygonal obstacles (possibly concave, never
convex-hulled), a robot start and a goal. ``load_world`` turns a ``worlds/NAME.toml`` file into a
:class:`WorldSpec`; anything malformed raises exactly one :class:`WorldError` whose text is one line,
``FILE: key.path: what is wrong``. Nothing here imports pymunk or rerun.
"""

from __future__ import annotations

import difflib
import functools
import math
import os
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import shapely
from shapely.validation import explain_validity

CIRCLE_SEGMENTS = 32
"""Number of vertices of the regular polygon a ``circle`` obstacle becomes."""

_EPS = 1e-9  # metres: slack for "on the border" / "just touching" comparisons


class WorldError(ValueError):
    """A malformed world file or dict.

    Attributes:
        source: file path (or ``"<memory>"``) the world came from.
        key: dotted key path of the offending value (``robot.start``, ``obstacles[2].polygon``), or
            ``file`` / ``toml`` for problems with the file itself.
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
    """A simple polygon: CCW vertices, not closed (the first vertex is not repeated), may be concave.

    ``kind`` is ``"circle"`` for the regular polygon made from a ``circle`` shorthand, else ``"polygon"``.
    """

    vertices: tuple[tuple[float, float], ...]
    kind: str = "polygon"


@dataclass(frozen=True, slots=True, kw_only=True)
class WorldSpec:
    """A validated scenario. Build one with :func:`load_world` or :func:`world_from_dict`.

    ``bounds`` is ``(xmin, ymin, xmax, ymax)`` in metres; ``controller`` holds the optional
    ``[controller]`` overrides as sorted ``(name, value)`` pairs.
    """

    name: str
    description: str = ""
    bounds: tuple[float, float, float, float]
    robot: RobotSpec
    sensor: SensorSpec = SensorSpec()
    goal: GoalSpec
    obstacles: tuple[ObstacleSpec, ...] = ()
    controller: tuple[tuple[str, float | int | str | bool], ...] = ()
    source: str = "<memory>"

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
            float64 array of shape ``(E, 2, 2)``: every obstacle edge ``a -> b`` (each polygon closed),
            then the 4 border edges (bottom, right, top, left; CCW).
        """
        return _geometry(self)[0].copy()

    def obstacle_polygons(self) -> list[shapely.Polygon]:
        """The obstacles as shapely polygons, in file order."""
        return [shapely.Polygon(o.vertices) for o in self.obstacles]

    def clearance(self, point: tuple[float, float] | np.ndarray) -> float:
        """Free distance between a robot disc centred at ``point`` and the nearest wall.

        Args:
            point: robot centre ``(x, y)`` in metres.

        Returns:
            Distance to the nearest obstacle boundary or border minus the robot radius; a point inside
            an obstacle or outside the bounds gets ``-(distance + radius)``.
        """
        dist, _, _, inside = _distances(self, point)
        blocked = bool(inside.any()) or not _in_bounds(self.bounds, point)
        radius = self.robot.radius_m
        return -(dist + radius) if blocked else dist - radius

    def controller_params(self) -> dict[str, float | int | str | bool]:
        """The ``[controller]`` overrides as a fresh dict."""
        return dict(self.controller)

    def to_toml(self) -> str:
        """Serialise to a world file that :func:`load_world` reads back to an equal spec (bar ``source``).

        Circle obstacles are written as their polygon plus ``kind = "circle"`` so they round-trip exactly.
        """
        out = [f"name = {_toml_value(self.name)}", f"description = {_toml_value(self.description)}",
               f"bounds = {_toml_value(self.bounds)}"]
        for table, spec, obj in (("robot", _ROBOT, self.robot), ("sensor", _SENSOR, self.sensor),
                                 ("goal", _GOAL, self.goal)):
            out += ["", f"[{table}]"]
            out += [f"{key} = {_toml_value(getattr(obj, attr))}" for key, (attr, _) in spec.items()]
        if self.controller:
            out += ["", "[controller]"]
            out += [f"{_toml_key(k)} = {_toml_value(v)}" for k, v in self.controller]
        for obstacle in self.obstacles:
            out += ["", "[[obstacles]]", f"polygon = {_toml_value(obstacle.vertices)}"]
            if obstacle.kind != "polygon":
                out.append(f"kind = {_toml_value(obstacle.kind)}")
        return "\n".join(out) + "\n"


def load_world(path: str | os.PathLike) -> WorldSpec:
    """Read and validate a world file.

    Args:
        path: a ``.toml`` world file.

    Returns:
        The validated world, with ``source`` set to ``str(path)``.

    Raises:
        WorldError: the file is missing, unreadable, not UTF-8, not TOML, empty, or not a valid world.
    """
    source = os.fspath(path)
    file = Path(source)
    if file.is_dir():
        raise WorldError(source, "file", "is a directory")
    if not file.exists():
        raise WorldError(source, "file", "no such file")
    try:
        raw = file.read_bytes()
    except OSError as exc:
        raise WorldError(source, "file", f"cannot read ({exc.strerror or exc})") from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        message = f"not valid UTF-8 (byte 0x{raw[exc.start]:02x} at offset {exc.start})"
        raise WorldError(source, "file", message) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise WorldError(source, "toml", str(exc)) from None
    if not data:
        raise WorldError(source, "file", "empty world file")
    return world_from_dict(data, source=source)


def world_from_dict(data: dict, *, source: str = "<memory>") -> WorldSpec:
    """Validate a parsed world file (the dict ``tomllib`` gives) and build the spec.

    Args:
        data: file contents, keys as in the file format (``radius``, ``range``, ...).
        source: where it came from, used in error messages and stored in the spec.

    Returns:
        The validated world.

    Raises:
        WorldError: the first problem found.
    """
    try:
        return _parse(data, source)
    except _Invalid as exc:
        raise WorldError(source, exc.key, exc.message) from None


# --- validation ------------------------------------------------------------------------------------


class _Invalid(Exception):
    def __init__(self, key: str, message: str):
        super().__init__(key, message)
        self.key, self.message = key, message


def _describe(value: object) -> str:
    names = {bool: "boolean", int: "integer", float: "float", str: "string", dict: "table",
             list: "array", tuple: "array"}
    name = names.get(type(value), type(value).__name__)
    if isinstance(value, bool):
        return f"boolean {str(value).lower()}"
    if isinstance(value, int | float | str):
        text = repr(value)
        return f"{name} {text if len(text) <= 40 else text[:37] + '...'}"
    return name


def _number(value: object, key: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise _Invalid(key, f"expected a number, got {_describe(value)}")
    if not _finite(value):
        raise _Invalid(key, f"must be finite, got {value}")
    return float(value)


def _finite(value: int | float) -> bool:
    try:
        return math.isfinite(value)
    except OverflowError:  # an int too large for a float
        return False


def _bounded(accept, rule: str):
    """A number converter that also checks ``accept(number)``, else says it "must be {rule}"."""

    def convert(value: object, key: str) -> float:
        number = _number(value, key)
        if not accept(number):
            raise _Invalid(key, f"must be {rule}, got {value}")
        return number

    return convert


_positive = _bounded(lambda x: x > 0, "> 0")
_non_negative = _bounded(lambda x: x >= 0, ">= 0")
_fov = _bounded(lambda x: 0 < x <= 360, "in (0, 360]")


def _count(value: object, key: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise _Invalid(key, f"expected an integer, got {_describe(value)}")
    if value < 1:
        raise _Invalid(key, f"must be >= 1, got {value}")
    return value


def _string(value: object, key: str) -> str:
    if not isinstance(value, str):
        raise _Invalid(key, f"expected a string, got {_describe(value)}")
    return value


def _vector(value: object, key: str, n: int, what: str = "") -> tuple[float, ...]:
    expected = f"{what}expected a list of {n} numbers"
    if not isinstance(value, list | tuple):
        raise _Invalid(key, f"{expected}, got {_describe(value)}")
    if len(value) != n:
        raise _Invalid(key, f"{expected}, got {len(value)} items")
    out = []
    for i, item in enumerate(value):
        if isinstance(item, bool) or not isinstance(item, int | float):
            raise _Invalid(key, f"{expected}, item [{i}] is {_describe(item)}")
        if not _finite(item):
            raise _Invalid(key, f"{what}must be finite, item [{i}] is {item}")
        out.append(float(item))
    return tuple(out)


def _pair(value: object, key: str) -> tuple[float, float]:
    return _vector(value, key, 2)


def _table(value: object, key: str, allowed, required=()) -> dict:
    if not isinstance(value, dict):
        raise _Invalid(key, f"expected a table, got {_describe(value)}")
    for name in value:
        if name not in allowed:
            close = difflib.get_close_matches(name, list(allowed), n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise _Invalid(_join(key, name), f"unknown key {name!r}{hint}")
    for name in required:
        if name not in value:
            raise _Invalid(_join(key, name), "missing required key")
    return value


def _join(key: str, name: str) -> str:
    return f"{key}.{name}" if key else name


def _fields(value: object, key: str, spec: dict, required=()) -> dict:
    """Check a table against ``spec`` (file key -> (attribute, converter)); return attribute kwargs."""
    table = _table(value, key, spec, required)
    return {attr: convert(table[name], _join(key, name)) for name, (attr, convert) in spec.items()
            if name in table}


_ROBOT = {"start": ("start", _pair), "radius": ("radius_m", _positive), "mass": ("mass_kg", _positive),
          "max_speed": ("max_speed_mps", _positive), "max_force": ("max_force_n", _positive),
          "heading_deg": ("heading_deg", _number)}
_SENSOR = {"rays": ("rays", _count), "range": ("range_m", _positive), "fov_deg": ("fov_deg", _fov),
           "noise_std": ("noise_std_m", _non_negative)}
_GOAL = {"position": ("position", _pair), "tolerance": ("tolerance_m", _positive)}
_TOP = ("name", "description", "bounds", "robot", "sensor", "goal", "obstacles", "controller")


def _parse(data: object, source: str) -> WorldSpec:
    if not isinstance(data, dict):
        raise _Invalid("file", f"expected a table at the top level, got {_describe(data)}")
    _table(data, "", _TOP, ("name", "bounds", "robot", "goal"))
    name = _string(data["name"], "name")
    if not name.strip():
        raise _Invalid("name", "must be a non-empty string")
    description = _string(data.get("description", ""), "description")
    bounds = _vector(data["bounds"], "bounds", 4)
    for axis, lo, hi in (("x", bounds[0], bounds[2]), ("y", bounds[1], bounds[3])):
        if hi <= lo:
            message = f"{axis}max must be > {axis}min (got {axis}min={lo:g}, {axis}max={hi:g})"
            raise _Invalid("bounds", message)
    robot = RobotSpec(**_fields(data["robot"], "robot", _ROBOT, ("start",)))
    sensor = SensorSpec(**_fields(data.get("sensor", {}), "sensor", _SENSOR))
    goal = GoalSpec(**_fields(data["goal"], "goal", _GOAL, ("position",)))
    obstacles = data.get("obstacles", [])
    if not isinstance(obstacles, list | tuple):
        raise _Invalid("obstacles", f"expected an array of tables, got {_describe(obstacles)}")
    world = WorldSpec(
        name=name, description=description, bounds=bounds, robot=robot, sensor=sensor, goal=goal,
        obstacles=tuple(_obstacle(o, f"obstacles[{i}]", bounds) for i, o in enumerate(obstacles)),
        controller=_controller(data.get("controller", {})), source=source)
    _check_placement(world, world.robot.start, "robot.start")
    _check_placement(world, world.goal.position, "goal.position")
    return world


def _controller(value: object) -> tuple[tuple[str, float | int | str | bool], ...]:
    if not isinstance(value, dict):
        raise _Invalid("controller", f"expected a table, got {_describe(value)}")
    for name, item in value.items():
        key = f"controller.{name}"
        if not isinstance(item, bool | int | float | str):
            raise _Invalid(key, f"expected a string, number or boolean, got {_describe(item)}")
        if isinstance(item, float) and not math.isfinite(item):
            raise _Invalid(key, f"must be finite, got {item}")
    return tuple(sorted(value.items()))


def _obstacle(value: object, key: str, bounds) -> ObstacleSpec:
    table = _table(value, key, ("polygon", "circle", "kind"))
    if ("polygon" in table) == ("circle" in table):
        raise _Invalid(key, "expected exactly one of 'polygon' or 'circle'")
    if "circle" in table:
        if "kind" in table:
            raise _Invalid(f"{key}.kind", "only allowed with 'polygon'")
        circle = _table(table["circle"], f"{key}.circle", ("center", "radius"), ("center", "radius"))
        center = _pair(circle["center"], f"{key}.circle.center")
        radius = _positive(circle["radius"], f"{key}.circle.radius")
        vertices = _circle_vertices(center, radius)
        if not all(_in_bounds(bounds, v) for v in vertices):
            raise _Invalid(f"{key}.circle", f"outside the bounds {_fmt(bounds)}")
        return ObstacleSpec(vertices=vertices, kind="circle")
    kind = table.get("kind", "polygon")
    if kind not in ("polygon", "circle"):
        raise _Invalid(f"{key}.kind", f"expected 'polygon' or 'circle', got {_describe(kind)}")
    vertices = _polygon(table["polygon"], f"{key}.polygon", bounds)
    if kind == "circle" and not _is_regular(vertices):
        raise _Invalid(f"{key}.kind", f"'circle' needs the {CIRCLE_SEGMENTS} vertices of a regular polygon")
    return ObstacleSpec(vertices=vertices, kind=kind)


def _polygon(value: object, key: str, bounds) -> tuple[tuple[float, float], ...]:
    if not isinstance(value, list | tuple):
        raise _Invalid(key, f"expected a list of [x, y] vertices, got {_describe(value)}")
    points = [_vector(v, key, 2, f"vertex {i}: ") for i, v in enumerate(value)]
    unique: list[tuple[float, ...]] = []  # drop repeated consecutive vertices and a closing copy of the first
    for p in points:
        if not unique or p != unique[-1]:
            unique.append(p)
    while len(unique) > 1 and unique[-1] == unique[0]:
        unique.pop()
    points = unique
    if len(points) < 3:
        raise _Invalid(key, f"needs at least 3 distinct vertices, got {len(points)}")
    for i, p in enumerate(points):
        if not _in_bounds(bounds, p):
            raise _Invalid(key, f"vertex {i} {_fmt(p)} is outside the bounds {_fmt(bounds)}")
    polygon = shapely.Polygon(points)
    if shapely.MultiPoint(points).convex_hull.area <= 1e-12 or (polygon.is_valid and polygon.area <= 1e-12):
        raise _Invalid(key, "zero area (collinear vertices)")
    if not polygon.is_valid:
        raise _Invalid(key, f"self-intersecting ({explain_validity(polygon)})")
    if not polygon.exterior.is_ccw:
        points = [points[0], *points[:0:-1]]  # reverse, keeping the first vertex first
    return tuple(points)


def _circle_vertices(center: tuple[float, float], radius: float) -> tuple[tuple[float, float], ...]:
    angles = [2.0 * math.pi * k / CIRCLE_SEGMENTS for k in range(CIRCLE_SEGMENTS)]
    return tuple((center[0] + radius * math.cos(a), center[1] + radius * math.sin(a)) for a in angles)


def _is_regular(vertices) -> bool:
    pts = np.asarray(vertices, dtype=float)
    if len(pts) != CIRCLE_SEGMENTS:
        return False
    radii = np.linalg.norm(pts - pts.mean(axis=0), axis=1)
    sides = np.linalg.norm(pts - np.roll(pts, 1, axis=0), axis=1)
    return bool(np.ptp(radii) <= 1e-6 * radii.mean() and np.ptp(sides) <= 1e-6 * sides.mean())


def _check_placement(world: WorldSpec, point: tuple[float, float], key: str) -> None:
    """The robot disc at ``point`` must lie inside the bounds and touch no obstacle."""
    radius = world.robot.radius_m
    _, border, obstacle_dist, inside = _distances(world, point)
    if border - radius < -_EPS:
        raise _Invalid(key, f"outside the bounds {_fmt(world.bounds)} (the robot disc of radius {radius:g} m "
                            f"must fit; clearance to the border {border - radius:.3g} m < 0)")
    for i, (dist, is_inside) in enumerate(zip(obstacle_dist, inside, strict=True)):
        if is_inside:
            raise _Invalid(key, f"inside obstacles[{i}]")
        if dist - radius < -_EPS:
            raise _Invalid(key, f"too close to obstacles[{i}] (clearance {dist - radius:.3g} m < 0)")


def _in_bounds(bounds, point) -> bool:
    x, y = float(point[0]), float(point[1])
    return (bounds[0] - _EPS <= x <= bounds[2] + _EPS) and (bounds[1] - _EPS <= y <= bounds[3] + _EPS)


def _fmt(values) -> str:
    return "[" + ", ".join(f"{v:g}" for v in values) + "]"


# --- geometry ---------------------------------------------------------------------------------------


@functools.lru_cache(maxsize=64)
def _geometry(world: WorldSpec) -> tuple[np.ndarray, np.ndarray]:
    """Edges ``(E, 2, 2)`` and, per edge, the index of its obstacle (-1 for the border)."""
    xmin, ymin, xmax, ymax = world.bounds
    corners = np.array([[xmin, ymin], [xmax, ymin], [xmax, ymax], [xmin, ymax]], dtype=float)
    rings = [np.asarray(o.vertices, dtype=float) for o in world.obstacles] + [corners]
    edges = np.concatenate([np.stack([r, np.roll(r, -1, axis=0)], axis=1) for r in rings])
    owner = np.concatenate([np.full(len(r), i) for i, r in enumerate(rings)])
    owner[-4:] = -1
    edges.setflags(write=False)
    return edges, owner


def _distances(world: WorldSpec, point) -> tuple[float, float, np.ndarray, np.ndarray]:
    """Distances from ``point``: to the nearest edge; to the border, signed (< 0 outside the bounds);
    per obstacle, to its boundary, and whether the point is inside it (crossing-number test)."""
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


# --- TOML writing -------------------------------------------------------------------------------------


def _toml_key(key: str) -> str:
    bare = key and all(c.isascii() and (c.isalnum() or c in "-_") for c in key)
    return key if bare else _toml_value(key)


def _toml_value(value: object) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value)  # shortest exact repr, valid TOML for finite floats
    if isinstance(value, str):
        escapes = {'"': '\\"', "\\": "\\\\", "\n": "\\n", "\t": "\\t", "\r": "\\r"}
        body = "".join(escapes.get(c, f"\\u{ord(c):04x}" if ord(c) < 0x20 or ord(c) == 0x7F else c)
                       for c in value)
        return f'"{body}"'
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {type(value).__name__} to TOML")
