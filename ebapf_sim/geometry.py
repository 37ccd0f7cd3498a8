"""Plane geometry: angle wrapping and a vectorised ray caster over static segments.

Pure numpy. The ray caster is the simulator's range sensor kernel; the tests check it against
pymunk's ``segment_query_first`` on the same segments.
"""

from __future__ import annotations

import math

import numpy as np


def wrap_angle(theta: float | np.ndarray) -> float | np.ndarray:
    """Wrap radians to ``[-pi, pi)``."""
    return (theta + math.pi) % (2.0 * math.pi) - math.pi


def wrap_deg(theta_deg: float | np.ndarray) -> float | np.ndarray:
    """Wrap degrees to ``[-180, 180)``."""
    return (theta_deg + 180.0) % 360.0 - 180.0


class EdgeIndex:
    """Static segments bucketed on a coarse grid so a ray scan only looks at nearby edges.

    Each bucket (side ``bucket_m``) lists every edge whose bounding box comes within ``reach_m``
    of the bucket, so a scan of range ``reach_m`` from any point in the bucket needs no other edge.
    The per-scan cost therefore depends on the local obstacle density, not on the world's size.

    Args:
        edges: ``(E, 2, 2)`` segments ``[[ax, ay], [bx, by]]``.
        reach_m: the largest ray length that will be cast.
        bounds: ``(xmin, ymin, xmax, ymax)`` region the rays start in.
    """

    def __init__(self, edges: np.ndarray, *, reach_m: float, bounds: tuple[float, float, float, float]):
        edges = np.asarray(edges, dtype=np.float64).reshape(-1, 2, 2)
        self.a = np.ascontiguousarray(edges[:, 0, :])
        self.d = np.ascontiguousarray(edges[:, 1, :] - edges[:, 0, :])
        lo = edges.min(axis=1)
        hi = edges.max(axis=1)
        self.reach_m = float(reach_m)
        self.bucket_m = max(self.reach_m / 2.0, 1e-3)
        self.x0, self.y0 = float(bounds[0]), float(bounds[1])
        nx = max(1, math.ceil((bounds[2] - bounds[0]) / self.bucket_m))
        ny = max(1, math.ceil((bounds[3] - bounds[1]) / self.bucket_m))
        self.nx, self.ny = nx, ny
        self._buckets: list[np.ndarray] = []
        for j in range(ny):
            by0 = self.y0 + j * self.bucket_m - self.reach_m
            by1 = self.y0 + (j + 1) * self.bucket_m + self.reach_m
            rows = (hi[:, 1] >= by0) & (lo[:, 1] <= by1)
            for i in range(nx):
                bx0 = self.x0 + i * self.bucket_m - self.reach_m
                bx1 = self.x0 + (i + 1) * self.bucket_m + self.reach_m
                sel = rows & (hi[:, 0] >= bx0) & (lo[:, 0] <= bx1)
                idx = np.flatnonzero(sel)
                self._buckets.append(idx)
        # per-bucket contiguous copies: the hot loop then does no fancy indexing
        self._bucket_a = [self.a[idx] for idx in self._buckets]
        self._bucket_d = [self.d[idx] for idx in self._buckets]
        self._bucket_box = [np.concatenate([lo[idx], hi[idx]], axis=1) for idx in self._buckets]

    def candidates(self, x: float, y: float, reach_m: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Edge starts and direction vectors that a ray of length ``reach_m`` from ``(x, y)`` may hit.

        The bucket's list is narrowed to edges whose bounding box meets the square of half-side
        ``reach_m`` around the point.
        """
        i = min(max(int((x - self.x0) / self.bucket_m), 0), self.nx - 1)
        j = min(max(int((y - self.y0) / self.bucket_m), 0), self.ny - 1)
        k = j * self.nx + i
        r = self.reach_m if reach_m is None else reach_m
        box = self._bucket_box[k]
        keep = (box[:, 2] >= x - r) & (box[:, 0] <= x + r) & (box[:, 3] >= y - r) & (box[:, 1] <= y + r)
        return self._bucket_a[k][keep], self._bucket_d[k][keep]

    def cast(self, origin: np.ndarray, dirs: np.ndarray, max_range: float) -> tuple[np.ndarray, np.ndarray]:
        """Cast rays from ``origin`` along unit ``dirs`` (N, 2).

        Returns:
            ``(ranges, hit)``: distance to the first edge along each ray (``max_range`` on a miss)
            and a boolean hit mask.
        """
        a, d = self.candidates(float(origin[0]), float(origin[1]), max_range)
        return cast_rays(origin, dirs, a, d, max_range)


def cast_rays(origin: np.ndarray, dirs: np.ndarray, a: np.ndarray, d: np.ndarray,
              max_range: float) -> tuple[np.ndarray, np.ndarray]:
    """First intersection of rays ``origin + t*dirs[k]``, ``0 <= t <= max_range``, with segments.

    Segments are ``a[e] + s*d[e]``, ``0 <= s <= 1``. Parallel segments never hit.

    Returns:
        ``(ranges, hit)`` arrays of shape ``(N,)``.
    """
    n = dirs.shape[0]
    if a.shape[0] == 0:
        return np.full(n, max_range), np.zeros(n, dtype=bool)
    w = a - origin  # (E, 2)
    ux = dirs[:, 0:1]
    uy = dirs[:, 1:2]
    dx = d[:, 0]
    dy = d[:, 1]
    denom = ux * dy - uy * dx  # (N, E)  u x d
    wxd = w[:, 0] * dy - w[:, 1] * dx  # (E,)   w x d
    wxu = w[:, 0] * uy - w[:, 1] * ux  # (N, E) w x u
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / denom  # parallel segments give inf/nan, which fail every test below
        t = wxd * inv
        s = wxu * inv
    miss = ~((t >= 0.0) & (t <= max_range) & (s >= 0.0) & (s <= 1.0))
    t[miss] = np.inf
    ranges = t.min(axis=1)
    hit = np.isfinite(ranges)
    ranges[~hit] = max_range
    return ranges, hit
