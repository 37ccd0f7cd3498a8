"""Plane geometry: points as float pairs, angle wrapping, and the ray caster over static segments.

The ray caster is the simulator's range sensor kernel, one loop compiled with numba (cached on disk:
see :mod:`ebapf_sim.jit`); the tests check it against pymunk's ``segment_query_first`` on the same
segments and against an all-pairs numpy reference.
"""

from __future__ import annotations

import math

import numpy as np

from ebapf_sim.jit import njit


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
        k = _bucket(x, y, self.x0, self.y0, self.bucket_m, self.nx, self.ny)
        return self._edges[self._cuts[k]:self._cuts[k + 1]]

    def candidates(self, x: float, y: float) -> tuple[np.ndarray, np.ndarray]:
        """Edge starts and direction vectors that a ray of length ``reach_m`` from ``(x, y)`` may hit."""
        idx = self.bucket_edges(x, y)
        return self.a[idx], self.d[idx]

    def cast(self, origin: np.ndarray, dirs: np.ndarray, max_range: float,
             angles: np.ndarray | None = None, ext: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Cast rays from ``origin`` along unit ``dirs`` (N, 2) against the static edges; ``max_range <= reach_m``.

        ``angles``, if given, are the rays' directions in radians, ascending within ``[-pi, pi)`` (the
        sensor caches them; without them they are computed and sorted here); only the (ray, edge)
        pairs where the ray lies in the edge's angular interval are intersected (see
        :func:`cast_rays_sorted`, which ``ext`` is passed on to).

        Returns:
            ``(ranges, hit)``: distance to the first edge along each ray (``max_range`` on a miss)
            and a boolean hit mask.
        """
        if angles is None:  # any directions: cast them in ascending order of angle
            ang = np.arctan2(dirs[:, 1], dirs[:, 0])
            order = np.argsort(ang, kind="stable")
            r_s, h_s = self.cast(origin, dirs[order], max_range, ang[order])
            ranges, hit = np.empty_like(r_s), np.empty_like(h_s)
            ranges[order], hit[order] = r_s, h_s
            return ranges, hit
        n = dirs.shape[0]
        ranges, hit = np.empty(n), np.empty(n, dtype=np.bool_)
        if ext is None:
            ext = np.concatenate([angles, angles + _TWO_PI])
        # the bucket lookup of bucket_edges() and the cast, in one compiled call (this runs every step)
        _cast_bucketed(float(origin[0]), float(origin[1]), dirs, ext, self.a, self.d, self._edges, self._cuts,
                       self.x0, self.y0, self.bucket_m, self.nx, self.ny, float(max_range), ranges, hit)
        return ranges, hit


_TWO_PI = 2.0 * math.pi
_ANGLE_EPS = 1e-9  # widen each edge's angular interval: the exact s-in-[0, 1] test decides at endpoints
_REACH_EPS = 1e-9  # an edge farther than the range by more than this cannot be hit (t >= its distance)


def cast_rays_sorted(origin: np.ndarray, dirs: np.ndarray, angles: np.ndarray, a: np.ndarray, d: np.ndarray,
                     max_range: float, ext: np.ndarray | None = None,
                     idx: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """First intersection of rays ``origin + t*dirs[k]``, ``0 <= t <= max_range``, with segments.

    Segments are ``a[e] + s*d[e]``, ``0 <= s <= 1`` (only those listed in ``idx``, if given); parallel
    segments never hit. ``angles`` are the rays' directions, ascending within ``[-pi, pi)``; ``ext`` may
    pass ``angles`` followed by ``angles + 2 pi`` precomputed.

    The work is done by one compiled loop (:func:`_cast_kernel`): a segment farther than ``max_range``
    is skipped, and each remaining one, seen from the origin, spans an angular interval shorter than pi
    whose rays are found by binary search over ``angles``, so the work grows with the number of
    (segment, ray) pairs that can actually meet rather than with rays x segments.

    Returns:
        ``(ranges, hit)``: distance to the first segment along each ray (``max_range`` on a miss) and a
        boolean hit mask.
    """
    if ext is None:
        ext = np.concatenate([angles, angles + _TWO_PI])
    if idx is None:
        idx = np.arange(a.shape[0], dtype=np.int32)
    ranges = np.empty(dirs.shape[0])
    hit = np.empty(dirs.shape[0], dtype=np.bool_)
    _cast_kernel(float(origin[0]), float(origin[1]), dirs, ext, a, d, idx, 0, idx.shape[0], float(max_range),
                 ranges, hit)
    return ranges, hit


@njit
def _bucket(x: float, y: float, x0: float, y0: float, bucket_m: float, nx: int, ny: int) -> int:  # pragma: no cover
    """The flat index of the bucket holding ``(x, y)`` (clamped to the grid of buckets)."""
    i = min(max(int((x - x0) / bucket_m), 0), nx - 1)
    j = min(max(int((y - y0) / bucket_m), 0), ny - 1)
    return j * nx + i


@njit
def _cast_bucketed(ox: float, oy: float, dirs: np.ndarray, ext: np.ndarray, a: np.ndarray, d: np.ndarray,
                   edges: np.ndarray, cuts: np.ndarray, x0: float, y0: float, bucket_m: float, nx: int, ny: int,
                   max_range: float, ranges: np.ndarray, hit: np.ndarray) -> None:  # pragma: no cover - compiled
    """:meth:`EdgeIndex.cast`'s work: the origin's bucket (:func:`_bucket`, as :meth:`EdgeIndex.bucket_edges`
    finds it), then :func:`_cast_kernel` over that bucket's edges."""
    k = _bucket(ox, oy, x0, y0, bucket_m, nx, ny)
    _cast_kernel(ox, oy, dirs, ext, a, d, edges, cuts[k], cuts[k + 1], max_range, ranges, hit)


@njit
def _cast_kernel(ox: float, oy: float, dirs: np.ndarray, ext: np.ndarray, a: np.ndarray, d: np.ndarray,
                 idx: np.ndarray, j0: int, j1: int, max_range: float, ranges: np.ndarray,
                 hit: np.ndarray) -> None:  # pragma: no cover - compiled
    """The ray kernel behind :func:`cast_rays_sorted`, over the edges ``idx[j0:j1]`` (writes ``ranges`` and ``hit``).

    ``t = (w x d) / (u x d)`` and ``s = (w x u) / (u x d)`` for ray ``u`` and segment ``a + s*d``,
    ``w = a - origin``: the same floating-point operations, in the same order, as the all-pairs numpy
    reference (``tests/oracles.py``), so both give identical ranges.
    """
    n = dirs.shape[0]
    for k in range(n):
        ranges[k] = np.inf
    lim = max_range + _REACH_EPS
    for j in range(j0, j1):
        e = idx[j]
        wx = a[e, 0] - ox
        wy = a[e, 1] - oy
        dx = d[e, 0]
        dy = d[e, 1]
        dd = dx * dx + dy * dy
        if dd == 0.0:
            continue  # a point: parallel to every ray
        s0 = min(max(-(wx * dx + wy * dy) / dd, 0.0), 1.0)  # the segment's point nearest the origin
        cx = wx + s0 * dx
        cy = wy + s0 * dy
        if cx * cx + cy * cy > lim * lim:
            continue
        ta = math.atan2(wy, wx)
        tb = math.atan2(wy + dy, wx + dx)
        lo = min(ta, tb)
        hi = max(ta, tb)
        if hi - lo > math.pi:  # the interval crosses the +-pi cut: it is [hi, lo + 2 pi]
            lo, hi = hi, lo + _TWO_PI
        k0 = _first_at_least(ext, lo - _ANGLE_EPS)
        k1 = _first_above(ext, hi + _ANGLE_EPS)
        wxd = wx * dy - wy * dx
        for kk in range(k0, k1):
            k = kk - n if kk >= n else kk
            ux = dirs[k, 0]
            uy = dirs[k, 1]
            denom = ux * dy - uy * dx
            if denom == 0.0:
                continue  # parallel: never a hit
            inv = 1.0 / denom
            t = wxd * inv
            s = (wx * uy - wy * ux) * inv
            if t >= 0.0 and t <= max_range and s >= 0.0 and s <= 1.0 and t < ranges[k]:
                ranges[k] = t
    for k in range(n):
        h = ranges[k] < np.inf
        hit[k] = h
        if not h:
            ranges[k] = max_range


def end_points(origin: np.ndarray, dirs: np.ndarray, ranges: np.ndarray) -> np.ndarray:
    """``origin + dirs * ranges[:, None]`` (the same arithmetic, one compiled loop: small numpy calls cost more)."""
    out = np.empty((dirs.shape[0], 2))
    _end_points(float(origin[0]), float(origin[1]), dirs, ranges, out)
    return out


@njit
def _end_points(ox: float, oy: float, dirs: np.ndarray, ranges: np.ndarray,
                out: np.ndarray) -> None:  # pragma: no cover - compiled
    for k in range(dirs.shape[0]):
        out[k, 0] = ox + dirs[k, 0] * ranges[k]
        out[k, 1] = oy + dirs[k, 1] * ranges[k]


@njit
def _first_at_least(v: np.ndarray, x: float) -> int:  # pragma: no cover - compiled
    """``np.searchsorted(v, x, "left")`` for ascending ``v`` (plain loops compile in a fraction of the time)."""
    lo, hi = 0, v.shape[0]
    while lo < hi:
        mid = (lo + hi) >> 1
        if v[mid] < x:
            lo = mid + 1
        else:
            hi = mid
    return lo


@njit
def _first_above(v: np.ndarray, x: float) -> int:  # pragma: no cover - compiled
    """``np.searchsorted(v, x, "right")`` for ascending ``v``."""
    lo, hi = 0, v.shape[0]
    while lo < hi:
        mid = (lo + hi) >> 1
        if v[mid] <= x:
            lo = mid + 1
        else:
            hi = mid
    return lo
