"""Writing a :class:`WorldSpec` back to a world file (TOML) that loads to an equal spec."""

from __future__ import annotations

from operator import attrgetter

from ebapf_sim.world.loader import FILE_KEYS
from ebapf_sim.world.spec import WorldSpec

__all__ = ["to_toml"]


def to_toml(world: WorldSpec) -> str:
    """Serialise to a world file that :func:`ebapf_sim.world.load_world` reads back to an equal spec.

    Every float is written as its shortest exact ``repr``. Circle obstacles are written as their
    polygon plus ``kind = "circle"`` so they round-trip exactly; holes go one ring a line. A
    ``[[robots]]`` world is written with ``[[robots]]`` (and no ``[robot]`` / ``[goal]``); movers are
    written with every key, a polygon mover's vertices relative to its centroid.
    """
    out = [f"name = {_value(world.name)}", f"description = {_value(world.description)}",
           f"bounds = {_value(world.bounds)}"]
    tables = (("sensor", world.sensor),) if world.multi_robot else \
        (("robot", world.robot), ("sensor", world.sensor), ("goal", world.goal))
    for table, obj in tables:
        out += ["", f"[{table}]"]
        out += [f"{key} = {_value(getattr(obj, attr))}" for key, attr in FILE_KEYS[table]]
    if world.controller:
        out += ["", "[controller]"]
        out += [f"{_key(k)} = {_value(v)}" for k, v in world.controller]
    for obstacle in world.obstacles:
        out += ["", "[[obstacles]]", f"polygon = {_value(obstacle.vertices)}"]
        if obstacle.holes:
            out += ["holes = [", *(f"  {_value(h)}," for h in obstacle.holes), "]"]
        if obstacle.kind != "polygon":
            out.append(f"kind = {_value(obstacle.kind)}")
    for agent in world.robots:
        out += ["", "[[robots]]"]
        out += [f"{key} = {_value(attrgetter(attr)(agent))}" for key, attr in FILE_KEYS["robots"]]
        if agent.controller is not None:
            out.append(f"controller = {_value(agent.controller)}")
    for mover in world.movers:
        out += ["", "[[movers]]"]
        if mover.kind == "circle":  # drawn at its first waypoint (only its radius is read back)
            out.append(f"circle = {{ center = {_value(mover.path[0])}, radius = {_value(mover.radius_m)} }}")
        else:  # relative to its centroid, as stored (a centred polygon is read back as written)
            out.append(f"polygon = {_value(mover.vertices)}")
        out.append(f"path = {_value(mover.path)}")
        out += [f"{key} = {_value(getattr(mover, attr))}" for key, attr in FILE_KEYS["movers"]]
    return "\n".join(out) + "\n"


def _key(key: str) -> str:
    bare = key and all(c.isascii() and (c.isalnum() or c in "-_") for c in key)
    return key if bare else _value(key)


def _value(value: object) -> str:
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
        return "[" + ", ".join(_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {type(value).__name__} to TOML")
