"""Plane geometry: points as float pairs, angle wrapping, and a vectorised ray caster over static segments.

Pure numpy. The ray caster is the simulator's range sensor kernel; the tests check it against
pymunk's ``segment_query_first`` on the same segments.
"""

from __future__ import annotations

import math

import numpy as np


def xy(p: np.ndarray | tuple[float, float]) -> tuple[float, float]:
    """The first two coordinates of a point as a pair of Python floats."""
    return float(p[0]), float(p[1])


def wrap_angle(theta: float | np.ndarray) -> float | np.ndarray:
    """Wrap radians to ``[-pi, pi)`` (the one angle wrap: scalars and arrays)."""
    return (theta + math.pi) % (2.0 * math.pi) - math.pi


class EdgeIndex:
    """Static segments bucketed on a grid so a ray scan only looks at nearby edges.

    Each bucket (side ``bucket_m`` = ``reach_m / 4``) lists every edge whose bounding box comes
    within ``reach_m`` of the bucket, so a scan of range ``reach_m`` from any point in the bucket
    needs no other edge. The per-scan cost therefore depends on the local obstacle density, not on
    the world's size.

    Args:
        edges: ``(E, 2, 2)`` segments ``[[ax, ay], [bx, by]]``.
        reach_m: the largest ray length that will be cast.
        bounds: ``(xmin, ymin, xmax, ymax)`` region the rays start in.
    """

    def __init__(self, edges: np.ndarray, *, reach_m: float, bounds: tuple[float, float, float, float]):
        edges = np.asarray(edges, dtype=np.float64).reshape(-1, 2, 2)
        self.a = np.ascontiguousarray(edges[:, 0, :])
        self.d = np.ascontiguousarray(edges[:, 1, :] - edges[:, 0, :])
        self.reach_m = float(reach_m)
        self.bucket_m = max(self.reach_m / 4.0, 1e-3)
        self.x0, self.y0 = float(bounds[0]), float(bounds[1])
        self.nx = max(1, math.ceil((bounds[2] - bounds[0]) / self.bucket_m))
        self.ny = max(1, math.ceil((bounds[3] - bounds[1]) / self.bucket_m))
        # the bucket range each edge's bounding box (grown by the reach) overlaps, as (edge, bucket) pairs
        inv = 1.0 / self.bucket_m
        lo = np.floor((edges.min(axis=1) - self.reach_m - [self.x0, self.y0]) * inv).astype(np.int64)
        hi = np.floor((edges.max(axis=1) + self.reach_m - [self.x0, self.y0]) * inv).astype(np.int64)
        lo = np.maximum(lo, 0)
        hi = np.minimum(hi, [self.nx - 1, self.ny - 1])
        spans = np.maximum(hi - lo + 1, 0)
        counts = spans[:, 0] * spans[:, 1]
        edge = np.repeat(np.arange(edges.shape[0]), counts)
        local = np.arange(int(counts.sum())) - np.repeat(np.cumsum(counts) - counts, counts)
        width = np.repeat(np.maximum(spans[:, 0], 1), counts)
        bx = np.repeat(lo[:, 0], counts) + local % width
        by = np.repeat(lo[:, 1], counts) + local // width
        bucket = by * self.nx + bx
        order = np.lexsort((edge, bucket))
        edge, bucket = edge[order].astype(np.int32), bucket[order]
        cuts = np.searchsorted(bucket, np.arange(self.nx * self.ny + 1))
        self._edges = edge
        self._cuts = cuts

    def bucket_edges(self, x: float, y: float) -> np.ndarray:
        """Indices of the edges a ray of length ``reach_m`` from ``(x, y)`` may hit."""
        i = min(max(int((x - self.x0) / self.bucket_m), 0), self.nx - 1)
        j = min(max(int((y - self.y0) / self.bucket_m), 0), self.ny - 1)
        k = j * self.nx + i
        return self._edges[self._cuts[k]:self._cuts[k + 1]]

    def candidates(self, x: float, y: float) -> tuple[np.ndarray, np.ndarray]:
        """Edge starts and direction vectors that a ray of length ``reach_m`` from ``(x, y)`` may hit."""
        idx = self.bucket_edges(x, y)
        return self.a[idx], self.d[idx]

    def cast(self, origin: np.ndarray, dirs: np.ndarray, max_range: float,
             angles: np.ndarray, ext: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Cast rays from ``origin`` along unit ``dirs`` (N, 2) pointing at ``angles``.

        ``angles`` are the rays' directions in radians, ascending within ``[-pi, pi)``; only the
        (ray, edge) pairs where the ray lies in the edge's angular interval are intersected (see
        :func:`cast_rays_sorted`, which ``ext`` is passed on to).

        Returns:
            ``(ranges, hit)``: distance to the first edge along each ray (``max_range`` on a miss)
            and a boolean hit mask.
        """
        a, d = self.candidates(float(origin[0]), float(origin[1]))
        return cast_rays_sorted(origin, dirs, angles, a, d, max_range, ext)


_TWO_PI = 2.0 * math.pi
_ANGLE_EPS = 1e-9  # widen each edge's angular interval: the exact s-in-[0, 1] test decides at endpoints


def cast_rays_sorted(origin: np.ndarray, dirs: np.ndarray, angles: np.ndarray, a: np.ndarray, d: np.ndarray,
                     max_range: float, ext: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """First intersection of rays ``origin + t*dirs[k]``, ``0 <= t <= max_range``, with segments.

    Segments are ``a[e] + s*d[e]``, ``0 <= s <= 1``; parallel segments never hit. The rays are sorted by
    angle and only pairs whose angles can meet are intersected.

    Each edge seen from the origin spans an angular interval shorter than pi; the rays inside it
    are found by binary search over ``angles`` (ascending, in ``[-pi, pi)``), so the work grows with
    the number of (edge, ray) pairs that can actually meet rather than with rays x edges. ``ext`` may
    pass ``angles`` followed by ``angles + 2 pi`` precomputed.
    """
    n = dirs.shape[0]
    if a.shape[0] == 0:
        return np.full(n, max_range), np.zeros(n, dtype=bool)
    w = a - origin
    b = w + d
    ta = np.arctan2(w[:, 1], w[:, 0])
    tb = np.arctan2(b[:, 1], b[:, 0])
    lo = np.minimum(ta, tb)
    hi = np.maximum(ta, tb)
    wrap = hi - lo > math.pi  # the interval crosses the +-pi cut: it is [hi, lo + 2 pi]
    lo, hi = np.where(wrap, hi, lo), np.where(wrap, lo + _TWO_PI, hi)
    if ext is None:
        ext = np.concatenate([angles, angles + _TWO_PI])
    k0 = np.searchsorted(ext, lo - _ANGLE_EPS, "left")
    k1 = np.searchsorted(ext, hi + _ANGLE_EPS, "right")
    counts = k1 - k0
    total = int(counts.sum())
    if total == 0:
        return np.full(n, max_range), np.zeros(n, dtype=bool)
    edge = np.repeat(np.arange(a.shape[0]), counts)
    start = np.repeat(k0 - (np.cumsum(counts) - counts), counts)
    ray = (np.arange(total) + start) % n
    u = dirs[ray]
    we = w[edge]
    de = d[edge]
    denom = u[:, 0] * de[:, 1] - u[:, 1] * de[:, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / denom
        t = (we[:, 0] * de[:, 1] - we[:, 1] * de[:, 0]) * inv
        s = (we[:, 0] * u[:, 1] - we[:, 1] * u[:, 0]) * inv
    ok = (t >= 0.0) & (t <= max_range) & (s >= 0.0) & (s <= 1.0)
    ranges = np.full(n, np.inf)
    np.minimum.at(ranges, ray[ok], t[ok])
    hit = np.isfinite(ranges)
    ranges[~hit] = max_range
    return ranges, hit
