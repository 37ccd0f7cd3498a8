"""The per-step buffer: preallocated arrays sent to rerun as ``send_columns`` batches."""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any

import numpy as np
import pyarrow as pa
import rerun as rr

from ebapf_sim.recording.style import FORCES, METRICS, FieldGeometry, entity_path, force_arrows
from ebapf_sim.types import StepRecord

BATCH_STEPS = 1000
"""Steps buffered before they are sent with ``send_columns`` (fewer, larger chunks keep the file's
footer index, which rerun holds in memory until the file is closed, small)."""
_STRIP_TYPE = rr.components.LineStrip2DBatch([]).as_arrow_array().type


# the columns of one step's row in StepBuffer.rows: step, time, x, y, the forces' (x, y), the metrics
_STEP, _TIME, _POS = 0, 1, slice(2, 4)
_FORCES = slice(4, 4 + 2 * len(FORCES))
_METRICS = 4 + 2 * len(FORCES)
_NCOL = _METRICS + len(METRICS)


class StepBuffer:
    """Preallocated per-step arrays, turned into ``send_columns`` batches.

    One step is one row of scalars (:attr:`rows`: step, time, position, the four forces, the
    metrics), the beams' end points and hit mask, and the cells it added: three array writes per
    step (four when cells were added). The robot's height on the potential surface
    (``/field/surface/robot``) is computed per batch, from the surface each row was logged under
    (:meth:`set_surface`).
    """

    def __init__(self, capacity: int, rays: int):
        self.cap, self.rays = capacity, rays
        self.rows = np.full((capacity, _NCOL), np.nan, np.float64)
        self.ends = np.zeros((capacity, rays, 2), np.float64)
        self.hit = np.zeros((capacity, rays), bool)
        self.occ = np.zeros((capacity * rays, 2), np.float64)  # newly known occupied cells (at most one per beam)
        self.occ_len = np.zeros(capacity, np.int64)
        self.no = 0
        self.has_scan = np.zeros(capacity, bool)
        self.n = 0
        self.prev: np.ndarray | None = None  # the last position of the previous batch
        # (first row, geometry, quantised potential) of each surface the rows were logged under
        self.surfaces: list[tuple[int, FieldGeometry, np.ndarray]] = []

    @property
    def full(self) -> bool:
        return self.n >= self.cap

    def set_surface(self, geometry: FieldGeometry, q: np.ndarray) -> None:
        """The potential surface (quantised image ``q``) under the rows appended from now on."""
        self.surfaces.append((self.n, geometry, q))

    def append(self, rec: StepRecord, new_cells: np.ndarray) -> None:
        """One step, with the centres of the occupied cells that became known at it."""
        k = self.n
        tr = rec.trace
        p, v, fa, fr, fs, ft = rec.position, rec.velocity, tr.f_att, tr.f_rep, tr.f_src, tr.f_total
        self.rows[k] = (rec.step, rec.time_s, p[0], p[1], fa[0], fa[1], fr[0], fr[1], fs[0], fs[1], ft[0], ft[1],
                        rec.distance_to_goal_m, math.hypot(v[0], v[1]), math.hypot(ft[0], ft[1]),
                        rec.true_clearance_m)
        scan = rec.scan
        self.ends[k] = scan.points
        self.hit[k] = scan.hit
        self.has_scan[k] = True
        self._add_cells(k, new_cells)
        self.n = k + 1

    def _add_cells(self, k: int, cells: np.ndarray) -> None:
        c = cells.shape[0]
        self.occ_len[k] = c
        if c == 0:
            return
        if self.no + c > self.occ.shape[0]:
            self.occ = np.concatenate([self.occ, np.zeros((max(c, self.occ.shape[0]), 2))])
        self.occ[self.no:self.no + c] = cells
        self.no += c

    def append_pose(self, step: int, time_s: float, pos: np.ndarray, dist: float,
                    new_cells: np.ndarray | None = None) -> None:
        """A row with only the pose, the distance to the goal and the cells seen there (the final state)."""
        if self.full:
            raise RuntimeError("flush before append_pose")
        k = self.n
        row = self.rows[k]
        row[:] = np.nan
        row[_STEP], row[_TIME], row[_POS] = step, time_s, pos
        row[_METRICS] = dist
        self._add_cells(k, np.zeros((0, 2)) if new_cells is None else new_cells)
        self.has_scan[k] = False
        self.n = k + 1

    def last_position(self) -> tuple[float, float]:
        p = self.rows[self.n - 1, _POS] if self.n else self.prev
        return (math.nan, math.nan) if p is None else (float(p[0]), float(p[1]))

    def clear(self) -> None:
        if self.n:
            self.prev = self.rows[self.n - 1, _POS].copy()
        self.n = 0
        self.no = 0
        if self.surfaces:  # the next batch starts under the last surface
            self.surfaces = [(0, *self.surfaces[-1][1:])]

    def batches(self, root: str) -> Iterator[tuple[str, list[rr.TimeColumn], Any]]:
        """``(entity, indexes, columns)`` for every per-step entity.

        Every array handed to rerun is a fresh copy: rerun may keep a zero-copy reference to a
        numpy array until it encodes the chunk on another thread, and the buffer is reused.
        A final pose row (see :meth:`append_pose`) is always the last row; it only has the pose,
        the path and the distance to the goal, so the other entities get one row fewer.
        """
        n = self.n
        m = n if self.has_scan[n - 1] else n - 1
        rows = self.rows[:n]
        steps, times = rows[:, _STEP].astype(np.int64), rows[:, _TIME].copy()
        pos = rows[:, _POS].copy()
        metrics = rows[:, _METRICS:_METRICS + len(METRICS)].T.copy()
        every = _time_columns(steps, times)
        yield entity_path("robot", root), every, rr.Points2D.columns(positions=pos)
        prev = np.vstack([pos[:1] if self.prev is None else self.prev[None], pos[:-1]])
        yield entity_path("path", root), every, rr.LineStrips2D.columns(strips=_segments(prev, pos))
        xyz = np.column_stack([pos, self._heights(pos)])
        yield entity_path("surface_robot", root), every, rr.Points3D.columns(positions=xyz)
        yield entity_path(METRICS[0], root), every, rr.Scalars.columns(scalars=metrics[0].copy())
        occ_len = self.occ_len[:n].copy()
        if occ_len.any():
            cut = np.flatnonzero(occ_len)  # only the steps that added cells
            cells = _time_columns(steps[cut].copy(), times[cut].copy())
            yield entity_path("occupancy", root), cells, rr.Points2D.columns(
                positions=self.occ[:self.no].copy()).partition(occ_len[cut])
        if m == 0:
            return
        idx = every if m == n else _time_columns(steps[:m].copy(), times[:m].copy())
        pos = pos[:m]
        for i, name in enumerate(METRICS[1:], start=1):
            yield entity_path(name, root), idx, rr.Scalars.columns(scalars=metrics[i, :m].copy())
        forces = rows[:m, _FORCES].reshape(m, len(FORCES), 2)
        for i, key in enumerate(FORCES):
            yield entity_path(key, root), idx, rr.Arrows2D.columns(origins=pos.copy(),
                                                                   vectors=force_arrows(forces[:, i]))
        origins = np.broadcast_to(pos[:, None, :], (m, self.rays, 2))
        rays = _segments(origins.reshape(-1, 2), self.ends[:m].reshape(-1, 2))
        yield entity_path("scan", root), idx, rr.LineStrips2D.columns(strips=rays).partition(np.full(m, self.rays))
        hit = self.hit[:m]
        lens = hit.sum(axis=1).astype(np.int64)
        hits = self.ends[:m][hit]  # a copy: the hit end points, step by step in beam order
        yield entity_path("hits", root), idx, rr.Points2D.columns(positions=hits).partition(lens)


    def _heights(self, pos: np.ndarray) -> np.ndarray:
        """Height of the surface under each of the buffered positions (0 before the first surface)."""
        z = np.zeros(pos.shape[0])
        for k, (first, geometry, q) in enumerate(self.surfaces):
            end = self.surfaces[k + 1][0] if k + 1 < len(self.surfaces) else pos.shape[0]
            z[first:end] = geometry.heights_at(q, pos[first:end])
        return z


def _time_columns(steps: np.ndarray, times: np.ndarray) -> list[rr.TimeColumn]:
    return [rr.TimeColumn("step", sequence=steps), rr.TimeColumn("sim_time", duration=times)]


def _segments(a: np.ndarray, b: np.ndarray) -> pa.Array:
    """Line strips ``a[i] -> b[i]`` as an arrow array (the fast path for many two-point strips)."""
    pts = np.empty((a.shape[0], 2, 2), np.float32)
    pts[:, 0], pts[:, 1] = a, b
    values = rr.components.Position2DBatch(pts.reshape(-1, 2)).as_arrow_array()
    offsets = pa.array(np.arange(0, 2 * a.shape[0] + 1, 2, dtype=np.int32))
    return pa.ListArray.from_arrays(offsets, values, type=_STRIP_TYPE)
