"""What moves, at one instant, as one robot's range sensor sees it: the movers and the other robots.

:class:`MovingShapes` holds circles (other robots, circular movers) and segments (the edges of
polygonal movers) in world coordinates, and casts a scan's beams against them (exact ray-circle and
ray-segment intersections, pure numpy). The static walls are cast by
:class:`~ebapf_sim.sensors.RangeSensor`'s edge index; a beam's range is the nearer of the two.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ebapf_sim.world import WorldSpec

_EMPTY_CIRCLES = np.empty((0, 3))
_EMPTY_SEGMENTS = np.empty((0, 2, 2))


@dataclass(frozen=True, slots=True)
class MovingShapes:
    """Circles ``(C, 3)`` as ``(x, y, r)`` and segments ``(S, 2, 2)``, world frame, at one instant."""

    circles: np.ndarray = field(default_factory=lambda: _EMPTY_CIRCLES)
    segments: np.ndarray = field(default_factory=lambda: _EMPTY_SEGMENTS)

    @property
    def empty(self) -> bool:
        return self.circles.shape[0] == 0 and self.segments.shape[0] == 0

    def cast(self, origin: np.ndarray, dirs: np.ndarray, ranges: np.ndarray,
             hit: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The beams ``origin + t * dirs`` (unit ``dirs``, ``(N, 2)``) shortened to the nearest moving
        shape nearer than ``ranges``: new ``(ranges, hit)`` arrays."""
        best = ranges.copy()
        got = hit.copy()
        ox, oy = float(origin[0]), float(origin[1])
        dx, dy = dirs[:, 0:1], dirs[:, 1:2]
        if self.circles.shape[0]:
            cx = self.circles[None, :, 0] - ox
            cy = self.circles[None, :, 1] - oy
            r = self.circles[None, :, 2]
            b = cx * dx + cy * dy                       # distance along the beam to the centre's foot
            disc = b * b - (cx * cx + cy * cy - r * r)
            with np.errstate(invalid="ignore"):
                root = np.sqrt(disc)
            t = np.where(b - root >= 0.0, b - root, 0.0)  # an origin inside a circle hits at once
            ok = (disc >= 0.0) & (b + root >= 0.0)
            t = np.where(ok, t, np.inf).min(axis=1)
            closer = t < best
            best = np.where(closer, t, best)
            got |= closer
        if self.segments.shape[0]:
            ax = self.segments[None, :, 0, 0] - ox
            ay = self.segments[None, :, 0, 1] - oy
            ex = self.segments[None, :, 1, 0] - self.segments[None, :, 0, 0]
            ey = self.segments[None, :, 1, 1] - self.segments[None, :, 0, 1]
            denom = dx * ey - dy * ex                   # cross(d, e)
            with np.errstate(invalid="ignore", divide="ignore"):
                t = (ax * ey - ay * ex) / denom         # along the beam
                u = (ax * dy - ay * dx) / denom         # along the segment
            ok = (denom != 0.0) & (t >= 0.0) & (u >= 0.0) & (u <= 1.0)
            t = np.where(ok, t, np.inf).min(axis=1)
            closer = t < best
            best = np.where(closer, t, best)
            got |= closer
        return best, got


def moving_shapes(world: WorldSpec, mover_positions: np.ndarray, robot_positions: np.ndarray,
                  exclude: int) -> MovingShapes:
    """The movers (reference points ``mover_positions``, ``(M, 2)``) and every robot but ``exclude``
    (centres ``robot_positions``, ``(R, 2)``) as shapes."""
    circles = []
    segments = []
    for mover, at in zip(world.movers, mover_positions, strict=True):
        if mover.kind == "circle":
            circles.append((float(at[0]), float(at[1]), mover.radius_m))
        else:
            ring = np.asarray(mover.vertices, dtype=float) + at
            segments.append(np.stack([ring, np.roll(ring, -1, axis=0)], axis=1))
    for k, (agent, at) in enumerate(zip(world.agents, robot_positions, strict=True)):
        if k != exclude:
            circles.append((float(at[0]), float(at[1]), agent.robot.radius_m))
    return MovingShapes(circles=np.array(circles, dtype=float).reshape(-1, 3),
                        segments=np.concatenate(segments) if segments else _EMPTY_SEGMENTS)
