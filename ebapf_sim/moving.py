"""What moves: where the movers are (:class:`MoverTrack`), and what one robot's range sensor sees of the
movers and the other robots at one instant (:class:`MovingShapes`).

:class:`MoverTrack` evaluates every mover's path position at a time in one vectorised pass, with the
same floating-point operations as :meth:`~ebapf_sim.world.spec.MoverSpec.position` (equal bit for bit).
:class:`MovingShapes` holds circles (other robots, circular movers) and segments (the edges of
polygonal movers) in world coordinates, and casts a scan's beams against them (exact ray-circle and
ray-segment intersections, one compiled loop). The static walls are cast by
:class:`~ebapf_sim.sensors.RangeSensor`'s edge index; a beam's range is the nearer of the two.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ebapf_sim.jit import njit
from ebapf_sim.world import WorldSpec
from ebapf_sim.world.spec import _path_geometry

_EMPTY_CIRCLES = np.empty((0, 3))
_EMPTY_SEGMENTS = np.empty((0, 2, 2))


@dataclass(frozen=True, slots=True)
class MovingShapes:
    """Circles ``(C, 3)`` as ``(x, y, r)`` and segments ``(S, 2, 2)``, world frame, at one instant."""

    circles: np.ndarray = field(default_factory=lambda: _EMPTY_CIRCLES)
    segments: np.ndarray = field(default_factory=lambda: _EMPTY_SEGMENTS)

    def cast(self, origin: np.ndarray, dirs: np.ndarray, ranges: np.ndarray,
             hit: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The beams ``origin + t * dirs`` (unit ``dirs``, ``(N, 2)``) shortened to the nearest moving
        shape nearer than ``ranges``: new ``(ranges, hit)`` arrays."""
        best = ranges.copy()
        got = hit.copy()
        _cast_moving(float(origin[0]), float(origin[1]), dirs, self.circles, self.segments, best, got)
        return best, got


@njit
def _cast_moving(ox: float, oy: float, dirs: np.ndarray, circles: np.ndarray, segments: np.ndarray,
                 best: np.ndarray, got: np.ndarray) -> None:
    """Shorten ``best`` (and set ``got``) where a beam meets a circle ``(x, y, r)`` or a segment first."""
    for i in range(dirs.shape[0]):
        dx = dirs[i, 0]
        dy = dirs[i, 1]
        for c in range(circles.shape[0]):
            cx = circles[c, 0] - ox
            cy = circles[c, 1] - oy
            r = circles[c, 2]
            b = cx * dx + cy * dy  # distance along the beam to the centre's foot
            disc = b * b - (cx * cx + cy * cy - r * r)
            if disc < 0.0:
                continue
            root = math.sqrt(disc)
            if b + root < 0.0:  # behind the sensor
                continue
            t = b - root if b - root >= 0.0 else 0.0  # a sensor inside a circle hits at once
            if t < best[i]:
                best[i] = t
                got[i] = True
        for k in range(segments.shape[0]):
            ax = segments[k, 0, 0] - ox
            ay = segments[k, 0, 1] - oy
            ex = segments[k, 1, 0] - segments[k, 0, 0]
            ey = segments[k, 1, 1] - segments[k, 0, 1]
            denom = dx * ey - dy * ex  # cross(d, e)
            if denom == 0.0:
                continue
            t = (ax * ey - ay * ex) / denom  # along the beam
            u = (ax * dy - ay * dx) / denom  # along the segment
            if t >= 0.0 and 0.0 <= u <= 1.0 and t < best[i]:
                best[i] = t
                got[i] = True


@njit
def _positions(t: float, offset: np.ndarray, speed: np.ndarray, length: np.ndarray, loop: np.ndarray,
               cum: np.ndarray, pts: np.ndarray, last: np.ndarray, out: np.ndarray) -> None:
    """:meth:`MoverSpec.arc` then :meth:`MoverSpec.position` for every mover (the same operations)."""
    for j in range(offset.shape[0]):
        total = length[j]
        s = offset[j] + speed[j] * t
        if total <= 0.0:
            s = 0.0
        elif loop[j]:
            s = s % total
        else:
            s = s % (2.0 * total)
            if s > total:
                s = 2.0 * total - s
        i = 0
        while i < cum.shape[1] and cum[j, i] <= s:  # the first cumulative length > s (padded with inf)
            i += 1
        i = min(max(i - 1, 0), last[j])
        c0 = cum[j, i]
        seg = cum[j, i + 1] - c0
        u = 0.0 if seg <= 0.0 else (s - c0) / seg
        ax, ay = pts[j, i, 0], pts[j, i, 1]
        bx, by = pts[j, i + 1, 0], pts[j, i + 1, 1]
        out[j, 0] = ax + u * (bx - ax)
        out[j, 1] = ay + u * (by - ay)


class MoverTrack:
    """Every mover's reference point at a time, in one vectorised pass (bit for bit
    :meth:`MoverSpec.position <ebapf_sim.world.spec.MoverSpec.position>`), and the shapes they make."""

    def __init__(self, world: WorldSpec):
        movers = world.movers
        self.n = len(movers)
        geo = [_path_geometry(m.waypoints) for m in movers]
        k = max((len(p) for p, _ in geo), default=2)
        self.pts = np.zeros((self.n, k, 2))
        self.cum = np.full((self.n, k), np.inf)
        self.last = np.zeros(self.n, dtype=np.intp)  # index of the last segment (K - 2)
        for j, (p, cum) in enumerate(geo):
            self.pts[j, : len(p)] = p
            self.cum[j, : len(cum)] = cum
            self.last[j] = len(p) - 2
        self.length = np.array([c[-1] for _, c in geo], dtype=float).reshape(-1)
        self.loop = np.array([m.mode == "loop" for m in movers], dtype=bool)
        self.speed = np.array([m.speed_mps for m in movers], dtype=float)
        self.offset = np.array([m.start_offset_m for m in movers], dtype=float)
        self.rows = np.arange(self.n)
        circle = [m.kind == "circle" for m in movers]
        self.circle_idx = np.flatnonzero(circle)
        self.radii = np.array([m.radius_m for m in movers], dtype=float)[self.circle_idx]
        polys = [j for j, c in enumerate(circle) if not c]
        self.poly_idx = np.array(polys, dtype=np.intp)
        rings = [np.asarray(movers[j].vertices, dtype=float) for j in polys]
        self.poly_edges = [np.stack([r, np.roll(r, -1, axis=0)], axis=1) for r in rings]  # about the centroid

    def positions(self, t_s: float) -> np.ndarray:
        """``(M, 2)`` reference points at time ``t_s``."""
        out = np.empty((self.n, 2))
        _positions(float(t_s), self.offset, self.speed, self.length, self.loop, self.cum, self.pts, self.last, out)
        return out

    def shapes(self, at: np.ndarray, robots: np.ndarray | None = None, radii: np.ndarray | None = None,
               exclude: int = -1) -> MovingShapes:
        """The movers with reference points ``at`` (``(M, 2)``) and the robots at ``robots`` (``(R, 2)``,
        radii ``radii``) but robot ``exclude``, as shapes."""
        circles = np.column_stack([at[self.circle_idx], self.radii]) if self.circle_idx.size else _EMPTY_CIRCLES
        if robots is not None and robots.shape[0]:
            keep = np.arange(robots.shape[0]) != exclude
            others = np.column_stack([robots[keep], radii[keep]])
            circles = others if circles.shape[0] == 0 else np.concatenate([circles, others])
        if self.poly_idx.size:
            segments = np.concatenate([e + at[j] for e, j in zip(self.poly_edges, self.poly_idx, strict=True)])
        else:
            segments = _EMPTY_SEGMENTS
        return MovingShapes(circles=np.ascontiguousarray(circles, dtype=float), segments=segments)
