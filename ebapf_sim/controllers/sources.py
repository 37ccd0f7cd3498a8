"""The EB-APF proximal repulsive source model: where a source appears and when it vanishes.

Angle model (paper, section 3.1.3): point A lies on the circle of radius ``R`` (``source_offset_m``) around the robot,
on the line from the nearest known obstacle through the robot, on the far side of the obstacle.
The source's angle is drawn from a Gaussian centred on A's angle with standard deviation
``sigma_deg``, wrapped to [-180°, 180°), and the source is placed at distance ``R``.

Vanish rules (``vanish``):

* ``spawn`` (default): the source lives until the robot leaves the circle of radius ``R`` around
  the point where the robot was when the source was injected. The source therefore acts for as
  long as the robot is still near the equilibrium it was meant to break.
* ``influence``: it lives until the robot's clearance to it exceeds the source's own range.
* ``literal``: the paper read literally, "when the robot is farther than R from the source".
  The source is placed at exactly R, so it vanishes as soon as the robot moves away from it at
  all, usually after one step, and EB-APF degenerates into classical APF. Kept to show that.
"""

from __future__ import annotations

import math

import numpy as np

from ebapf_sim.geometry import wrap_angle
from ebapf_sim.types import Event, VirtualSource

VANISH_RULES = ("spawn", "influence", "literal")


def point_a_angle(robot: np.ndarray, nearest_obstacle: np.ndarray) -> float:
    """Angle (rad) of point A: from the nearest obstacle through the robot."""
    return math.atan2(float(robot[1] - nearest_obstacle[1]), float(robot[0] - nearest_obstacle[0]))


def draw_source_angle(rng: np.random.Generator, theta_a: float, sigma_deg: float) -> float:
    """Gaussian angle around ``theta_a`` (rad), wrapped to [-pi, pi)."""
    return float(wrap_angle(theta_a + rng.normal(0.0, math.radians(sigma_deg))))


def has_vanished(rule: str, source: VirtualSource, robot: np.ndarray, robot_radius_m: float) -> bool:
    """Whether ``source`` has vanished with the robot at ``robot``."""
    x, y = float(robot[0]), float(robot[1])
    if rule == "spawn":
        return math.hypot(x - source.spawn_point[0], y - source.spawn_point[1]) > source.radius_m
    if rule == "influence":
        return math.hypot(x - source.position[0], y - source.position[1]) - robot_radius_m > source.influence_m
    if rule == "literal":
        return math.hypot(x - source.position[0], y - source.position[1]) > source.radius_m + 1e-9
    raise ValueError(f"vanish: unknown rule {rule!r} (choose from {', '.join(VANISH_RULES)})")


def vanished_event(source: VirtualSource, step: int, why: str) -> Event:
    """The ``source_vanished`` event of ``source`` at ``step``: detail ``"source ID WHY"``."""
    return Event("source_vanished", step, source.position, f"source {source.ident} {why}", (("source", source.ident),))
