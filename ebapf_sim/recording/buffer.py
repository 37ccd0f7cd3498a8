"""The per-step buffer: preallocated arrays sent to rerun as ``send_columns`` batches."""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any

import numpy as np
import pyarrow as pa
import rerun as rr

from ebapf_sim.recording.style import FORCES, METRICS, entity_path, force_arrows
from ebapf_sim.types import StepRecord

BATCH_STEPS = 1000
"""Steps buffered before they are sent with ``send_columns`` (fewer, larger chunks keep the file's
footer index, which rerun holds in memory until the file is closed, small)."""
_STRIP_TYPE = rr.components.LineStrip2DBatch([]).as_arrow_array().type


class StepBuffer:
    """Preallocated per-step arrays, turned into ``send_columns`` batches."""

    def __init__(self, capacity: int, rays: int):
        self.cap, self.rays = capacity, rays
        self.step = np.zeros(capacity, np.int64)
        self.time = np.zeros(capacity, np.float64)
        self.pos = np.zeros((capacity, 2), np.float64)
        self.forces = np.zeros((len(FORCES), capacity, 2), np.float64)
        self.metrics = np.full((len(METRICS), capacity), np.nan, np.float64)
        self.z = np.zeros(capacity, np.float64)
        self.ends = np.zeros((capacity, rays, 2), np.float64)
        self.hits = np.zeros((capacity * rays, 2), np.float64)
        self.hit_len = np.zeros(capacity, np.int64)
        self.occ = np.zeros((capacity * rays, 2), np.float64)  # newly known occupied cells (at most one per beam)
        self.occ_len = np.zeros(capacity, np.int64)
        self.no = 0
        self.has_scan = np.zeros(capacity, bool)
        self.n = 0
        self.nh = 0
        self.prev: np.ndarray | None = None  # the last position of the previous batch

    @property
    def full(self) -> bool:
        return self.n >= self.cap

    def append(self, rec: StepRecord, z: float, new_cells: np.ndarray) -> None:
        """One step, with the centres of the occupied cells that became known at it."""
        k = self.n
        self.step[k] = rec.step
        self.time[k] = rec.time_s
        self.pos[k] = rec.position
        tr = rec.trace
        f = self.forces
        f[0, k], f[1, k], f[2, k], f[3, k] = tr.f_att, tr.f_rep, tr.f_src, tr.f_total
        m = self.metrics
        m[0, k] = rec.distance_to_goal_m
        m[1, k] = math.hypot(rec.velocity[0], rec.velocity[1])
        m[2, k] = math.hypot(tr.f_total[0], tr.f_total[1])
        m[3, k] = rec.true_clearance_m
        self.z[k] = z
        scan = rec.scan
        self.ends[k] = scan.points
        hits = scan.points[scan.hit]
        h = hits.shape[0]
        self.hits[self.nh:self.nh + h] = hits
        self.hit_len[k] = h
        self.has_scan[k] = True
        self.nh += h
        self._add_cells(k, new_cells)
        self.n = k + 1

    def _add_cells(self, k: int, cells: np.ndarray) -> None:
        c = cells.shape[0]
        if self.no + c > self.occ.shape[0]:
            self.occ = np.concatenate([self.occ, np.zeros((max(c, self.occ.shape[0]), 2))])
        self.occ[self.no:self.no + c] = cells
        self.occ_len[k] = c
        self.no += c

    def append_pose(self, step: int, time_s: float, pos: np.ndarray, dist: float, z: float,
                    new_cells: np.ndarray | None = None) -> None:
        """A row with only the pose, the distance to the goal and the cells seen there (the final state)."""
        if self.full:
            raise RuntimeError("flush before append_pose")
        k = self.n
        self.step[k], self.time[k], self.pos[k], self.z[k] = step, time_s, pos, z
        self.metrics[:, k] = np.nan
        self.metrics[0, k] = dist
        self.hit_len[k] = 0
        self._add_cells(k, np.zeros((0, 2)) if new_cells is None else new_cells)
        self.has_scan[k] = False
        self.n = k + 1

    def last_position(self) -> tuple[float, float]:
        p = self.pos[self.n - 1] if self.n else self.prev
        return (math.nan, math.nan) if p is None else (float(p[0]), float(p[1]))

    def clear(self) -> None:
        if self.n:
            self.prev = self.pos[self.n - 1].copy()
        self.n = 0
        self.nh = 0
        self.no = 0

    def batches(self, root: str) -> Iterator[tuple[str, list[rr.TimeColumn], Any]]:
        """``(entity, indexes, columns)`` for every per-step entity.

        Every array handed to rerun is a fresh copy: rerun may keep a zero-copy reference to a
        numpy array until it encodes the chunk on another thread, and the buffer is reused.
        A final pose row (see :meth:`append_pose`) is always the last row; it only has the pose,
        the path and the distance to the goal, so the other entities get one row fewer.
        """
        n = self.n
        m = n if self.has_scan[n - 1] else n - 1
        steps, times = self.step[:n].copy(), self.time[:n].copy()
        pos = self.pos[:n].copy()
        metrics = self.metrics[:, :n].copy()
        every = _time_columns(steps, times)
        yield entity_path("robot", root), every, rr.Points2D.columns(positions=pos)
        prev = np.vstack([pos[:1] if self.prev is None else self.prev[None], pos[:-1]])
        yield entity_path("path", root), every, rr.LineStrips2D.columns(strips=_segments(prev, pos))
        xyz = np.column_stack([pos, self.z[:n]])
        yield entity_path("surface_robot", root), every, rr.Points3D.columns(positions=xyz)
        yield entity_path(METRICS[0], root), every, rr.Scalars.columns(scalars=metrics[0])
        occ_len = self.occ_len[:n].copy()
        if occ_len.any():
            rows = np.flatnonzero(occ_len)  # only the steps that added cells
            cells = _time_columns(steps[rows].copy(), times[rows].copy())
            yield entity_path("occupancy", root), cells, rr.Points2D.columns(
                positions=self.occ[:self.no].copy()).partition(occ_len[rows])
        if m == 0:
            return
        idx = every if m == n else _time_columns(steps[:m].copy(), times[:m].copy())
        pos = pos[:m]
        for i, name in enumerate(METRICS[1:], start=1):
            yield entity_path(name, root), idx, rr.Scalars.columns(scalars=metrics[i, :m].copy())
        for i, key in enumerate(FORCES):
            yield entity_path(key, root), idx, rr.Arrows2D.columns(origins=pos.copy(),
                                                                   vectors=force_arrows(self.forces[i, :m]))
        origins = np.broadcast_to(pos[:, None, :], (m, self.rays, 2))
        rays = _segments(origins.reshape(-1, 2), self.ends[:m].reshape(-1, 2))
        yield entity_path("scan", root), idx, rr.LineStrips2D.columns(strips=rays).partition(np.full(m, self.rays))
        lens = self.hit_len[:m].copy()
        hits = self.hits[:int(lens.sum())].copy()
        yield entity_path("hits", root), idx, rr.Points2D.columns(positions=hits).partition(lens)


def _time_columns(steps: np.ndarray, times: np.ndarray) -> list[rr.TimeColumn]:
    return [rr.TimeColumn("step", sequence=steps), rr.TimeColumn("sim_time", duration=times)]


def _segments(a: np.ndarray, b: np.ndarray) -> pa.Array:
    """Line strips ``a[i] -> b[i]`` as an arrow array (the fast path for many two-point strips)."""
    pts = np.empty((a.shape[0], 2, 2), np.float32)
    pts[:, 0], pts[:, 1] = a, b
    values = rr.components.Position2DBatch(pts.reshape(-1, 2)).as_arrow_array()
    offsets = pa.array(np.arange(0, 2 * a.shape[0] + 1, 2, dtype=np.int32))
    return pa.ListArray.from_arrays(offsets, values, type=_STRIP_TYPE)
