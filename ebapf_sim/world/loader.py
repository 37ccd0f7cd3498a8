"""The strict world-file loader: ``worlds/NAME.toml`` (or a parsed dict) to a :class:`WorldSpec`.

Anything malformed raises exactly one :class:`WorldError` whose text is one line,
``FILE: key.path: what is wrong``. The file format is described in the README ("World files").
"""

from __future__ import annotations

import math
import os
import tomllib
from pathlib import Path

import numpy as np
import shapely
from shapely.validation import explain_validity

from ebapf_sim.limits import LIMITS, describe
from ebapf_sim.validate import did_you_mean
from ebapf_sim.world.spec import (
    CIRCLE_SEGMENTS,
    EPS_M,
    MAP_SUFFIXES,
    AgentSpec,
    GoalSpec,
    MoverSpec,
    ObstacleSpec,
    RobotSpec,
    SensorSpec,
    WorldError,
    WorldSpec,
    distances,
    in_bounds,
)

__all__ = ["FILE_KEYS", "load_world", "world_from_dict"]

_AREA_EPS = 1e-12  # m²: a ring enclosing less than this has zero area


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
    if Path(source).suffix.lower() in MAP_SUFFIXES and Path(source).is_file():
        raise WorldError(source, "file", "a grid map, not a world file: open it with ebapf_sim.world.open_world "
                                         "(or import_map, with the map's options)")
    text = read_text(source)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise WorldError(source, "toml", str(exc)) from None
    except RecursionError:  # thousands of nested arrays or inline tables
        raise WorldError(source, "toml", f"nested too deeply ({describe('file.depth')})") from None
    if not data:
        raise WorldError(source, "file", "empty world file")
    if not LIMITS["file.depth"].accepts(_depth(data)):
        raise WorldError(source, "toml", f"nested more than {LIMITS['file.depth'].hi:g} levels deep "
                                         f"({describe('file.depth')})")
    return world_from_dict(data, source=source)


def _depth(data: object) -> int:
    """How deeply tables and arrays nest in ``data`` (a scalar is 0), without recursion."""
    deepest, todo = 0, [(data, 1)]
    while todo:
        item, level = todo.pop()
        children = item.values() if isinstance(item, dict) else item if isinstance(item, list) else None
        if children is None:
            continue
        deepest = max(deepest, level)
        if level > LIMITS["file.depth"].hi:
            return level
        todo.extend((c, level + 1) for c in children if isinstance(c, dict | list))
    return deepest


def read_text(source: str) -> str:
    """The file ``source`` as UTF-8 text, or a one-line :class:`WorldError` (missing, a directory,
    unreadable, not UTF-8)."""
    file = Path(source)
    if file.is_dir():
        raise WorldError(source, "file", "is a directory")
    if not file.exists():
        raise WorldError(source, "file", "no such file")
    if not file.is_file():  # a FIFO would wait for a writer, a device may never end
        raise WorldError(source, "file", "not a regular file (a FIFO, a device or a socket)")
    try:
        size = file.stat().st_size
        if size > LIMITS["file.bytes"].hi:
            raise WorldError(source, "file", f"{size:,} bytes: too large ({describe('file.bytes')})")
        raw = file.read_bytes()
    except OSError as exc:
        raise WorldError(source, "file", f"cannot read ({exc.strerror or exc})") from None
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        message = f"not valid UTF-8 (byte 0x{raw[exc.start]:02x} at offset {exc.start})"
        raise WorldError(source, "file", message) from None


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


def _limited(convert, limit: str):
    """``convert``, then the documented range ``LIMITS[limit]`` (:mod:`ebapf_sim.limits`)."""

    def checked(value: object, key: str):
        number = convert(value, key)
        if not LIMITS[limit].accepts(number):
            raise _Invalid(key, f"{describe(limit)} (got {_shown(value)})")
        return number

    return checked


def _shown(value: object) -> str:
    return f"{float(value):g}" if isinstance(value, int) and abs(value) >= 10**12 else str(value)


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
            raise _Invalid(_join(key, name), f"unknown key {name!r}{did_you_mean(name, allowed)}")
    for name in required:
        if name not in value:
            raise _Invalid(_join(key, name), "missing required key")
    return value


def _join(key: str, name: str) -> str:
    return f"{key}.{name}" if key else name


def _fields(value: object, key: str, spec: dict, required=()) -> dict:
    """Check a table against ``spec`` (file key -> (attribute, converter)); return attribute kwargs."""
    return _convert(_table(value, key, spec, required), key, spec)


def _convert(table: dict, key: str, spec: dict) -> dict:
    """The attribute kwargs of the keys of ``table`` that ``spec`` names (a table already checked)."""
    return {attr: convert(table[name], _join(key, name)) for name, (attr, convert) in spec.items()
            if name in table}


def _choice(*choices: str):
    """A string converter that accepts only ``choices`` (with the near one suggested)."""

    def convert(value: object, key: str) -> str:
        text = _string(value, key)
        if text not in choices:
            options = " or ".join(repr(c) for c in choices)
            raise _Invalid(key, f"expected {options}, got {_describe(value)}{did_you_mean(text, choices)}")
        return text

    return convert


def _controller_name(value: object, key: str) -> str:
    """A registered controller name (``ebapf_sim.controllers.controller_names()``)."""
    from ebapf_sim.controllers import controller_names  # here: the world layer does not need them otherwise

    name = _string(value, key)
    names = controller_names()
    if name not in names:
        raise _Invalid(key, f"unknown controller {name!r}{did_you_mean(name, names)}; choose from {', '.join(names)}")
    return name


_ROBOT = {"start": ("start", _pair), "radius": ("radius_m", _limited(_positive, "robot.radius")),
          "mass": ("mass_kg", _limited(_positive, "robot.mass")),
          "max_speed": ("max_speed_mps", _limited(_positive, "robot.max_speed")),
          "max_force": ("max_force_n", _limited(_positive, "robot.max_force")),
          "heading_deg": ("heading_deg", _limited(_number, "robot.heading_deg"))}
_SENSOR = {"rays": ("rays", _limited(_count, "sensor.rays")), "range": ("range_m", _limited(_positive, "sensor.range")),
           "fov_deg": ("fov_deg", _fov), "noise_std": ("noise_std_m", _limited(_non_negative, "sensor.noise_std"))}
_GOAL = {"position": ("position", _pair), "tolerance": ("tolerance_m", _limited(_positive, "goal.tolerance"))}
_AGENT_GOAL = {"goal": ("position", _pair), "goal_tolerance": ("tolerance_m", _limited(_positive, "goal.tolerance"))}
"""The goal keys of a ``[[robots]]`` table (its other keys are :data:`_ROBOT`'s and ``controller``)."""
_AGENT = {**_ROBOT, **_AGENT_GOAL, "controller": ("controller", _controller_name)}
_MOVER = {"speed": ("speed_mps", _limited(_positive, "movers.speed")), "mode": ("mode", _choice("bounce", "loop")),
          "start_offset_m": ("start_offset_m", _limited(_non_negative, "movers.start_offset_m"))}
"""The scalar keys of a ``[[movers]]`` table; its shape (``circle`` / ``polygon``) and ``path`` are parsed apart."""
_MOVER_KEYS = ("circle", "polygon", "path", *_MOVER)
_TOP = ("name", "description", "bounds", "robot", "sensor", "goal", "obstacles", "controller", "movers", "robots")
_NOWHERE = (-math.inf, -math.inf, math.inf, math.inf)  # "bounds" for a mover's shape: drawn anywhere

FILE_KEYS: dict[str, tuple[tuple[str, str], ...]] = {
    table: tuple((key, attr) for key, (attr, _) in spec.items())
    for table, spec in (("robot", _ROBOT), ("sensor", _SENSOR), ("goal", _GOAL), ("movers", _MOVER))}
FILE_KEYS["robots"] = (*((key, f"robot.{attr}") for key, (attr, _) in _ROBOT.items()),
                       *((key, f"goal.{attr}") for key, (attr, _) in _AGENT_GOAL.items()))
"""Per table (``robot``, ``sensor``, ``goal``): the ``(file key, attribute)`` pairs, in file order; for
``movers`` the scalar keys (after the shape and ``path``); for ``robots`` the ``(file key, dotted attribute of
the AgentSpec)`` pairs bar ``controller`` (written only when set)."""


def _parse(data: object, source: str) -> WorldSpec:
    if not isinstance(data, dict):
        raise _Invalid("file", f"expected a table at the top level, got {_describe(data)}")
    _table(data, "", _TOP, ("name", "bounds"))
    name = _string(data["name"], "name")
    if not name.strip():
        raise _Invalid("name", "must be a non-empty string")
    description = _string(data.get("description", ""), "description")
    bounds = _vector(data["bounds"], "bounds", 4)
    for i, v in enumerate(bounds):
        if not LIMITS["bounds"].accepts(v):
            raise _Invalid("bounds", f"item [{i}] {describe('bounds')} (got {v:g})")
    for axis, lo, hi in (("x", bounds[0], bounds[2]), ("y", bounds[1], bounds[3])):
        if hi <= lo:
            message = f"{axis}max must be > {axis}min (got {axis}min={lo:g}, {axis}max={hi:g})"
            raise _Invalid("bounds", message)
        if not LIMITS["bounds.size"].accepts(hi - lo):
            raise _Invalid("bounds", f"the {'width' if axis == 'x' else 'height'} {describe('bounds.size')} "
                                     f"(got {hi - lo:g})")
    _check_sizes(data)
    agents = _agents(data)
    sensor = SensorSpec(**_fields(data.get("sensor", {}), "sensor", _SENSOR))
    obstacles = tuple(_obstacle(o, f"obstacles[{i}]", bounds) for i, o in enumerate(_array(data, "obstacles")))
    movers = tuple(_mover(m, f"movers[{i}]", bounds) for i, m in enumerate(_array(data, "movers")))
    world = WorldSpec(
        name=name, description=description, bounds=bounds, robot=agents[0].robot, sensor=sensor,
        goal=agents[0].goal, obstacles=obstacles, controller=_controller(data.get("controller", {})),
        movers=movers, robots=agents if "robots" in data else (), source=source)
    if world.multi_robot:
        start_keys = [f"robots[{i}].start" for i in range(len(agents))]
        goal_keys = [f"robots[{i}].goal" for i in range(len(agents))]
    else:
        start_keys, goal_keys = ["robot.start"], ["goal.position"]
    for agent, start_key, goal_key in zip(agents, start_keys, goal_keys, strict=True):
        _check_placement(world, agent.robot.start, start_key, agent.robot.radius_m)
        _check_placement(world, agent.goal.position, goal_key, agent.robot.radius_m)
    _check_apart(agents, [a.robot.start for a in agents], start_keys)
    _check_apart(agents, [a.goal.position for a in agents], goal_keys)
    for i, mover in enumerate(movers):  # movers may pass over obstacles and goals, never start on a robot
        for agent, start_key in zip(agents, start_keys, strict=True):
            gap = mover.distance(agent.robot.start, 0.0) - agent.robot.radius_m
            if gap < -EPS_M:
                raise _Invalid(f"movers[{i}]", f"at t = 0 (at {_fmt(mover.position(0.0))}) it overlaps the robot "
                                               f"at {start_key} {_fmt(agent.robot.start)} "
                                               f"(clearance {gap:.3g} m < 0)")
    return world


def _check_sizes(data: dict) -> None:
    """The documented limits on the numbers of obstacles, movers, robots and vertices, checked before any geometry."""
    total = 0
    for key in ("obstacles", "movers", "robots"):
        items = data.get(key, [])
        if not isinstance(items, list | tuple):
            continue  # reported with its key by _array
        if not LIMITS[key].accepts(len(items)):
            raise _Invalid(key, f"{len(items):,} {key}: the count {describe(key)}")
        for o in items:
            if isinstance(o, dict) and key != "robots":
                rings = [o.get("polygon"), o.get("path")] + (list(o["holes"]) if isinstance(o.get("holes"), list)
                                                            else [])
                total += sum(len(r) for r in rings if isinstance(r, list)) + (CIRCLE_SEGMENTS if "circle" in o else 0)
    if total > LIMITS["obstacles.vertices"].hi:
        raise _Invalid("obstacles", f"{total:,} vertices in all: the total {describe('obstacles.vertices')}")


def _array(data: dict, key: str) -> list:
    """The array of tables ``data[key]`` (``[[key]]`` in the file), empty if absent."""
    items = data.get(key, [])
    if not isinstance(items, list | tuple):
        raise _Invalid(key, f"expected an array of tables, got {_describe(items)}")
    return list(items)


def _agents(data: dict) -> tuple[AgentSpec, ...]:
    """The robots: the one ``[robot]`` + ``[goal]``, or every ``[[robots]]`` table (never both)."""
    if "robots" not in data:
        for key in ("robot", "goal"):
            if key not in data:
                raise _Invalid(key, "missing required key (a world has [robot] + [goal], or [[robots]])")
        robot = RobotSpec(**_fields(data["robot"], "robot", _ROBOT, ("start",)))
        goal = GoalSpec(**_fields(data["goal"], "goal", _GOAL, ("position",)))
        return (AgentSpec(robot=robot, goal=goal),)
    for key in ("robot", "goal"):
        if key in data:
            raise _Invalid(key, "not allowed with [[robots]] (a world has [robot] + [goal], or [[robots]], "
                                "each with its own start and goal)")
    items = _array(data, "robots")
    if not items:
        raise _Invalid("robots", "expected at least one [[robots]] table, got an empty array")
    agents = []
    for i, item in enumerate(items):
        key = f"robots[{i}]"
        table = _table(item, key, _AGENT, ("start", "goal"))
        agents.append(AgentSpec(robot=RobotSpec(**_convert(table, key, _ROBOT)),
                                goal=GoalSpec(**_convert(table, key, _AGENT_GOAL)),
                                controller=_convert(table, key, _AGENT).get("controller")))
    return tuple(agents)


def _check_apart(agents, points, keys) -> None:
    """Robot discs at ``points`` (one per agent) must not overlap: centres apart by more than the radii."""
    for j in range(1, len(points)):
        for i in range(j):
            need = agents[i].robot.radius_m + agents[j].robot.radius_m
            apart = math.dist(points[i], points[j])
            if apart <= need:
                raise _Invalid(keys[j], f"too close to {keys[i]} ({apart:.3g} m apart, must be > {need:g} m, "
                                        "the sum of the radii)")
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
    table = _table(value, key, ("polygon", "holes", "circle", "kind"))
    if ("polygon" in table) == ("circle" in table):
        raise _Invalid(key, "expected exactly one of 'polygon' or 'circle'")
    if "circle" in table:
        for extra in ("kind", "holes"):
            if extra in table:
                raise _Invalid(f"{key}.{extra}", "only allowed with 'polygon'")
        circle = _table(table["circle"], f"{key}.circle", ("center", "radius"), ("center", "radius"))
        center = _pair(circle["center"], f"{key}.circle.center")
        radius = _positive(circle["radius"], f"{key}.circle.radius")
        vertices = _circle_vertices(center, radius)
        if not all(in_bounds(bounds, v) for v in vertices):
            raise _Invalid(f"{key}.circle", f"outside the bounds {_fmt(bounds)}")
        return ObstacleSpec(vertices=vertices, kind="circle")
    kind = table.get("kind", "polygon")
    if kind not in ("polygon", "circle"):
        raise _Invalid(f"{key}.kind", f"expected 'polygon' or 'circle', got {_describe(kind)}")
    vertices = _ring(table["polygon"], f"{key}.polygon", bounds, ccw=True)
    if kind == "circle" and not _is_regular(vertices):
        raise _Invalid(f"{key}.kind", f"'circle' needs the {CIRCLE_SEGMENTS} vertices of a regular polygon")
    holes = _holes(table.get("holes", []), f"{key}.holes", vertices, bounds)
    if holes and kind == "circle":
        raise _Invalid(f"{key}.holes", "not allowed with kind = 'circle'")
    return ObstacleSpec(vertices=vertices, holes=holes, kind=kind)


def _mover(value: object, key: str, bounds) -> MoverSpec:
    """A ``[[movers]]`` table: its shape (drawn anywhere), a path whose every waypoint keeps it in the bounds."""
    table = _table(value, key, _MOVER_KEYS, ("path", "speed"))
    if ("polygon" in table) == ("circle" in table):
        raise _Invalid(key, "expected exactly one of 'polygon' or 'circle'")
    if "circle" in table:
        circle = _table(table["circle"], f"{key}.circle", ("center", "radius"), ("center", "radius"))
        _pair(circle["center"], f"{key}.circle.center")  # checked, then unused: only the form matters
        shape = {"radius_m": _positive(circle["radius"], f"{key}.circle.radius")}
    else:
        vertices = _ring(table["polygon"], f"{key}.polygon", _NOWHERE, ccw=True)
        c = shapely.Polygon(vertices).centroid
        if math.hypot(c.x, c.y) > EPS_M:  # else already centred: kept as is, so a written world reads back equal
            vertices = tuple((x - c.x, y - c.y) for x, y in vertices)
        shape = {"vertices": vertices}
    path = _path(table["path"], f"{key}.path", table.get("mode") == "loop")
    mover = MoverSpec(path=path, **shape, **_convert(table, key, _MOVER))
    for i, p in enumerate(path):  # the shape translates along straight segments: its waypoints suffice
        if mover.kind == "circle":
            r = mover.radius_m
            corners = ((p[0] - r, p[1] - r), (p[0] + r, p[1] + r))
        else:
            corners = mover.outline(p)
        if not all(in_bounds(bounds, q) for q in corners):
            raise _Invalid(f"{key}.path", f"at waypoint {i} {_fmt(p)} the {mover.kind} is not inside the bounds "
                                          f"{_fmt(bounds)}")
    return mover


def _path(value: object, key: str, loop: bool) -> tuple[tuple[float, float], ...]:
    """At least 2 distinct waypoints; repeated consecutive ones (and, for a loop, a closing copy of the
    first) are dropped, as for polygon vertices."""
    if not isinstance(value, list | tuple):
        raise _Invalid(key, f"expected a list of [x, y] waypoints, got {_describe(value)}")
    points: list[tuple[float, float]] = []
    for i, v in enumerate(value):
        p = _vector(v, key, 2, f"waypoint {i}: ")
        if not points or p != points[-1]:
            points.append(p)
    while loop and len(points) > 1 and points[-1] == points[0]:
        points.pop()
    if len(points) < 2:
        raise _Invalid(key, f"needs at least 2 distinct waypoints, got {len(points)}")
    return tuple(points)


def _ring(value: object, key: str, bounds, *, ccw: bool) -> tuple[tuple[float, float], ...]:
    """A simple ring of at least 3 distinct vertices in the bounds, oriented CCW (or CW)."""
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
        if not in_bounds(bounds, p):
            raise _Invalid(key, f"vertex {i} {_fmt(p)} is outside the bounds {_fmt(bounds)}")
    coords = np.asarray(points, dtype=float)
    polygon = shapely.Polygon(coords)
    if shapely.multipoints(coords).convex_hull.area <= _AREA_EPS or (polygon.is_valid and polygon.area <= _AREA_EPS):
        raise _Invalid(key, "zero area (collinear vertices)")
    if not polygon.is_valid:
        raise _Invalid(key, f"self-intersecting ({explain_validity(polygon)})")
    if polygon.exterior.is_ccw != ccw:
        points = [points[0], *points[:0:-1]]  # reverse, keeping the first vertex first
    return tuple(points)


def _holes(value: object, key: str, shell_ring, bounds) -> tuple[tuple[tuple[float, float], ...], ...]:
    """Holes of one polygon: simple rings strictly inside the shell, not overlapping one another.

    Rings may touch at isolated points (as in a valid OGC polygon), never along a segment.
    """
    if not isinstance(value, list | tuple):
        raise _Invalid(key, f"expected a list of rings, got {_describe(value)}")
    shell = shapely.Polygon(shell_ring)
    rings = []
    for j, item in enumerate(value):
        hole_key = f"{key}[{j}]"
        ring = _ring(item, hole_key, bounds, ccw=False)
        hole = shapely.Polygon(ring)
        if not shell.covers(hole):
            raise _Invalid(hole_key, "not inside the polygon")
        with_shell = shapely.Polygon(shell_ring, [ring])
        if not with_shell.is_valid:
            raise _Invalid(hole_key, f"touches the outer ring ({explain_validity(with_shell)})")
        rings.append(ring)
    if len(rings) > 1:
        polys = [shapely.Polygon(r) for r in rings]
        tree = shapely.STRtree(polys)
        a, b = tree.query(polys, predicate="intersects")
        for i, j in sorted({(int(min(p, q)), int(max(p, q))) for p, q in zip(a, b, strict=True) if p != q},
                           key=lambda ij: (ij[1], ij[0])):
            common = polys[i].intersection(polys[j])
            if common.area > 0.0:
                raise _Invalid(f"{key}[{j}]", f"overlaps holes[{i}]")
            if common.length > 0.0:
                raise _Invalid(f"{key}[{j}]", f"touches holes[{i}] along a segment")
    if rings:
        whole = shapely.Polygon(shell_ring, rings)
        if not whole.is_valid:  # e.g. holes touching in a loop that cuts the polygon in two
            raise _Invalid(key, f"invalid polygon ({explain_validity(whole)})")
    return tuple(rings)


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


def _check_placement(world: WorldSpec, point: tuple[float, float], key: str, radius: float) -> None:
    """The robot disc of ``radius`` at ``point`` must lie inside the bounds and touch no obstacle (a hole is free)."""
    _, border, obstacle_dist, inside = distances(world, point)
    if border - radius < -EPS_M:
        raise _Invalid(key, f"outside the bounds {_fmt(world.bounds)} (the robot disc of radius {radius:g} m "
                            f"must fit; clearance to the border {border - radius:.3g} m < 0)")
    hit = np.flatnonzero(inside | (obstacle_dist - radius < -EPS_M))
    if hit.size:
        i = int(hit[0])
        if inside[i]:
            raise _Invalid(key, f"inside obstacles[{i}]")
        raise _Invalid(key, f"too close to obstacles[{i}] (clearance {obstacle_dist[i] - radius:.3g} m < 0)")


def _fmt(values) -> str:
    return "[" + ", ".join(f"{v:g}" for v in values) + "]"
