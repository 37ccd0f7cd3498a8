"""The range sensor: beam geometry and scans of the static world.

``beam_angles`` is the one definition of beam spacing. A 360° sensor spaces ``N`` beams by
``360/N`` (no duplicate beam at ±180°); a narrower field of view spans ``[-fov/2, +fov/2]``
inclusive, ``fov/(N-1)`` apart, centred on the heading.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ebapf_sim.geometry import EdgeIndex, end_points, wrap_angle

if TYPE_CHECKING:
    from ebapf_sim.moving import MovingShapes


def beam_angles(rays: int, fov_deg: float) -> np.ndarray:
    """Beam angles (rad) relative to the heading."""
    if rays < 1:
        raise ValueError("rays must be >= 1")
    fov = math.radians(fov_deg)
    if fov_deg >= 360.0:
        return -math.pi + np.arange(rays) * (2.0 * math.pi / rays)
    if rays == 1:
        return np.zeros(1)
    return np.linspace(-fov / 2.0, fov / 2.0, rays)


@dataclass(slots=True)  # built every step: not frozen (3x cheaper to build); treat as read-only
class Scan:
    """One sweep of the range sensor.

    Attributes:
        origin: sensor position (world frame).
        angles: beam directions in the world frame (rad).
        ranges: measured range per beam (m); ``range_max`` where nothing was hit.
        hit: whether the beam hit an obstacle within range.
        points: end point of every beam (the hit point, or the point at ``range_max``).
    """

    origin: np.ndarray
    angles: np.ndarray
    ranges: np.ndarray
    hit: np.ndarray
    points: np.ndarray


class RangeSensor:
    """``N`` rays over a field of view, cast against the world's static edges.

    The rays never see the robot itself (static edges are cast against, plus the moving shapes
    :meth:`scan` is given: the movers and the other robots). Range noise,
    if any, is Gaussian with ``noise_std_m``, drawn from the generator passed to ``scan``,
    applied to hits only and clipped to ``[0, range_m]``.
    """

    def __init__(self, *, rays: int, range_m: float, fov_deg: float, noise_std_m: float,
                 edges: np.ndarray, bounds: tuple[float, float, float, float]):
        self.rays = rays
        self.range_m = float(range_m)
        self.fov_deg = float(fov_deg)
        self.noise_std_m = float(noise_std_m)
        self.rel_angles = beam_angles(rays, fov_deg)
        self._beam_cache: tuple | None = None
        self.index = EdgeIndex(edges, reach_m=self.range_m, bounds=bounds)

    def scan(self, origin: np.ndarray, heading_rad: float, rng: np.random.Generator | None = None,
             moving: MovingShapes | None = None) -> Scan:
        """Cast all beams from ``origin`` with the sensor pointing at ``heading_rad`` (and against the
        ``moving`` shapes of this instant, if any)."""
        angles, dirs, order, sorted_angles, ext = self._beams(heading_rad)
        if order is None:
            ranges, hit = self.index.cast(origin, dirs, self.range_m, sorted_angles, ext)
        else:
            r_s, h_s = self.index.cast(origin, dirs[order], self.range_m, sorted_angles, ext)
            ranges, hit = np.empty_like(r_s), np.empty_like(h_s)
            ranges[order], hit[order] = r_s, h_s
        if moving is not None:
            ranges, hit = moving.cast(origin, dirs, ranges, hit)
        if self.noise_std_m > 0.0 and rng is not None:
            noisy = ranges + rng.normal(0.0, self.noise_std_m, ranges.shape[0])
            ranges = np.where(hit, np.clip(noisy, 0.0, self.range_m), ranges)
        points = end_points(origin, dirs, ranges)
        return Scan(origin=origin, angles=angles, ranges=ranges, hit=hit, points=points)

    def clone(self) -> RangeSensor:
        """A sensor like this one that shares its (read-only) edge index."""
        twin = copy.copy(self)
        twin._beam_cache = None
        return twin

    def _beams(self, heading_rad: float) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray, np.ndarray]:
        """World-frame beam angles and directions for a heading, and their ascending order (cached)."""
        cached = self._beam_cache
        if cached is not None and cached[0] == heading_rad:
            return cached[1]
        angles = self.rel_angles + heading_rad
        dirs = np.column_stack([np.cos(angles), np.sin(angles)])
        wrapped = wrap_angle(angles)
        order = np.argsort(wrapped, kind="stable")
        srt = wrapped[order]
        ext = np.concatenate([srt, srt + 2.0 * math.pi])
        if np.array_equal(order, np.arange(order.shape[0])):
            beams = (angles, dirs, None, srt, ext)
        else:
            beams = (angles, dirs, order, srt, ext)
        self._beam_cache = (heading_rad, beams)
        return beams
