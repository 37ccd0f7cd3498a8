"""Reference implementations the tests compare the fast code with (never used by the package)."""

from __future__ import annotations

import numpy as np


def cast_rays(origin: np.ndarray, dirs: np.ndarray, a: np.ndarray, d: np.ndarray,
              max_range: float) -> tuple[np.ndarray, np.ndarray]:
    """First intersection of rays ``origin + t*dirs[k]``, ``0 <= t <= max_range``, with segments, all pairs.

    Segments are ``a[e] + s*d[e]``, ``0 <= s <= 1``. Parallel segments never hit. Every (ray, segment)
    pair is intersected: the reference for :func:`ebapf_sim.geometry.cast_rays_sorted`.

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


def dense_shortest_path(polygons, start, goal, radius_m: float, bounds, quad_segs: int) -> float | None:
    """Length of :func:`ebapf_sim.optimal.shortest_path` with the whole visibility graph built.

    The same nodes (start, goal, convex corners of the approximate free region) and the same rules
    (tangency with tolerance ``-1e-9 * extent**2``, exact ``dwithin`` edge test), but every node pair
    is tried (``O(V^2)``) and the graph goes to scipy's Dijkstra: the reference for the lazy A*, its
    tangent index and its blocking raster. ``None`` if the goal is unreachable.
    """
    import math

    import shapely
    from scipy.sparse import coo_array
    from scipy.sparse.csgraph import dijkstra

    from ebapf_sim.optimal import _corners, _free_space

    start, goal = np.asarray(start, dtype=float), np.asarray(goal, dtype=float)
    if np.array_equal(start, goal):
        return 0.0
    obstacles = shapely.union_all(list(polygons))
    clear = radius_m - 1e-9

    def visible(a, b):
        return ~shapely.dwithin(obstacles, shapely.linestrings(np.stack([a, b], axis=-2)), clear)

    if visible(start, goal):
        return math.dist(start, goal)
    region = _free_space(list(polygons), radius_m, bounds, quad_segs)
    corners, prev, nxt = _corners(region)
    nodes = np.concatenate([[start, goal], corners])
    pad = np.full((2, 2), np.nan)
    prev, nxt = np.concatenate([pad, prev]), np.concatenate([pad, nxt])

    def perp_unit(w):
        norm = np.hypot(w[:, 0], w[:, 1])[:, None]
        w = np.divide(w, norm, out=np.zeros_like(w), where=norm > 0)
        return w[:, 1], -w[:, 0]

    (pux, puy), (pvx, pvy) = perp_unit(prev - nodes), perp_unit(nxt - nodes)
    tol = -1e-9 * float(np.ptp(nodes, axis=0).max()) ** 2
    n = len(nodes)
    i, j = np.triu_indices(n, k=1)
    dx, dy = nodes[j, 0] - nodes[i, 0], nodes[j, 1] - nodes[i, 1]
    ok = np.ones(len(i), dtype=bool)
    for end in (i, j):
        ok &= (dx * pux[end] + dy * puy[end]) * (dx * pvx[end] + dy * pvy[end]) >= tol
    for end in (0, 1):  # an end inside the approximation joins every corner
        if not region.covers(shapely.points(nodes[end])):
            ok |= (i == end) & (j >= 2)
    i, j = i[ok], j[ok]
    keep = visible(nodes[i], nodes[j])
    i, j = i[keep], j[keep]
    w = np.maximum(np.hypot(*(nodes[i] - nodes[j]).T), 1e-12)
    dist = dijkstra(coo_array((w, (i, j)), shape=(n, n)).tocsr(), directed=False, indices=0)
    return float(dist[1]) if np.isfinite(dist[1]) else None
