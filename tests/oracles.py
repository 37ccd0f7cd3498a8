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
