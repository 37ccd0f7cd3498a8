"""What waits to be sent: per-step rows in preallocated arrays, and the occasional rows (field images,
events, sources), all sent as ``send_columns`` batches.

Logging a row with ``rr.log`` costs 50-250 us of Python in rerun (more between two steps, with the caches
cold), sending a whole column about 0.1 ms: so nothing is logged row by row while the episode runs. A
step's data is written into arrays (:class:`StepBuffer`); a field image, an event or a change of the
sources is kept as it came (:class:`FieldFrames`, :class:`Rows`), and all of it is turned into columns
together, every :data:`BATCH_STEPS` steps and at the end. Each row holds exactly what logging it alone
would have held (the same components, values and times); only the chunks differ.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any

import numpy as np
import rerun as rr

from ebapf_sim.recording import columns as col
from ebapf_sim.recording.style import FORCES, METRICS, FieldGeometry, entity_path, force_arrows
from ebapf_sim.recording.template import Template
from ebapf_sim.types import FieldImage, StepRecord

BATCH_STEPS = 1000
"""Steps buffered before they are sent with ``send_columns`` (fewer, larger chunks keep the file's
footer index, which rerun holds in memory until the file is closed, small)."""
FRAMES_MAX = 32
"""Field images kept at most before they are sent (each holds a copy of its potential: 64 KB at 128 x 128)."""

# the columns of one step's row in StepBuffer.rows: step, time, x, y, the forces' (x, y), the metrics
_STEP, _TIME, _POS = 0, 1, slice(2, 4)
_FORCES = slice(4, 4 + 2 * len(FORCES))
_METRICS = 4 + 2 * len(FORCES)
_NCOL = _METRICS + len(METRICS)
_NO_CELLS = np.zeros((0, 2))

Batch = tuple[str, list[rr.TimeColumn], list[rr.ComponentColumn]]
"""``(entity, index columns, component columns)``: the arguments of one ``send_columns`` call."""


def nanoseconds(times_s: list[float] | np.ndarray) -> np.ndarray:
    """``sim_time`` values (s) as rerun's ``set_time`` turns them into nanoseconds (rounded), for the
    occasional rows: the same times as when each was logged on its own."""
    return np.array([round(1e9 * float(t)) for t in times_s], np.int64).astype("timedelta64[ns]")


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
        self.ends = np.zeros((capacity, rays, 2), np.float32)  # rerun stores points as float32
        self.hit = np.zeros((capacity, rays), bool)
        self.occ = np.zeros((capacity * rays, 2), np.float64)  # newly known occupied cells (at most one per beam)
        self.occ_len = np.zeros(capacity, np.int64)  # cells added at each row (0 unless written)
        self.no = 0
        self.final_pose = False  # the last row is a final pose (append_pose): only the pose, path and distance
        self.n = 0
        self.prev: np.ndarray | None = None  # the last position of the previous batch
        # (first row, geometry, quantised potential) of each surface the rows were logged under
        self.surfaces: list[tuple[int, FieldGeometry, np.ndarray]] = []

    def set_surface(self, row: int, geometry: FieldGeometry, q: np.ndarray) -> None:
        """The potential surface (quantised image ``q``) under the rows from ``row`` on."""
        self.surfaces.append((row, geometry, q))

    def append(self, rec: StepRecord, new_cells: np.ndarray) -> None:
        """One step, with the centres of the occupied cells that became known at it."""
        k = self.n
        tr = rec.trace
        vx, vy = rec.velocity.tolist()
        fx, fy = tr.f_total.tolist()
        self.rows[k] = (rec.step, rec.time_s, *rec.position.tolist(), *tr.f_att.tolist(), *tr.f_rep.tolist(),
                        *tr.f_src.tolist(), fx, fy, rec.distance_to_goal_m, math.hypot(vx, vy), math.hypot(fx, fy),
                        rec.true_clearance_m)
        scan = rec.scan
        self.ends[k] = scan.points
        self.hit[k] = scan.hit
        if new_cells.shape[0]:
            self._add_cells(k, new_cells)
        self.n = k + 1

    def _add_cells(self, k: int, cells: np.ndarray) -> None:
        c = cells.shape[0]
        self.occ_len[k] = c
        if self.no + c > self.occ.shape[0]:
            self.occ = np.concatenate([self.occ, np.zeros((max(c, self.occ.shape[0]), 2))])
        self.occ[self.no:self.no + c] = cells
        self.no += c

    def append_pose(self, step: int, time_s: float, pos: np.ndarray, dist: float,
                    new_cells: np.ndarray | None = None) -> None:
        """A row with only the pose, the distance to the goal and the cells seen there (the final state)."""
        if self.n >= self.cap:
            raise RuntimeError("flush before append_pose")
        k = self.n
        row = self.rows[k]
        row[:] = np.nan
        row[_STEP], row[_TIME], row[_POS] = step, time_s, pos
        row[_METRICS] = dist
        if new_cells is not None and new_cells.shape[0]:
            self._add_cells(k, new_cells)
        self.final_pose = True
        self.n = k + 1

    def last_position(self) -> tuple[float, float]:
        p = self.rows[self.n - 1, _POS] if self.n else self.prev
        return (math.nan, math.nan) if p is None else (float(p[0]), float(p[1]))

    def clear(self) -> None:
        if self.n:
            self.prev = self.rows[self.n - 1, _POS].copy()
        self.occ_len[:self.n] = 0
        self.n = 0
        self.final_pose = False
        self.no = 0
        if self.surfaces:  # the next batch starts under the last surface
            self.surfaces = [(0, *self.surfaces[-1][1:])]

    def batches(self, root: str) -> Iterator[Batch]:
        """``(entity, indexes, columns)`` for every per-step entity.

        Every array handed to rerun is a fresh copy (the column builders copy): rerun may keep a
        zero-copy reference to an array until it encodes the chunk on another thread, and the buffer is
        reused. A final pose row (see :meth:`append_pose`) is always the last row; it only has the pose,
        the path and the distance to the goal, so the other entities get one row fewer.
        """
        n = self.n
        m = n - 1 if self.final_pose else n
        rows = self.rows[:n]
        steps, times = rows[:, _STEP].astype(np.int64), rows[:, _TIME].copy()
        pos = rows[:, _POS]
        every = col.time_columns(steps, times)
        yield entity_path("robot", root), every, [col.pairs(rr.Points2D.descriptor_positions(), pos)]
        prev = np.vstack([pos[:1] if self.prev is None else self.prev[None], pos[:-1]])
        yield entity_path("path", root), every, [col.segments2d(rr.LineStrips2D.descriptor_strips(), prev, pos)]
        xyz = np.column_stack([pos, self._heights(pos)])
        yield entity_path("surface_robot", root), every, [col.triples(rr.Points3D.descriptor_positions(), xyz)]
        metric = rr.Scalars.descriptor_scalars()
        yield entity_path(METRICS[0], root), every, [col.scalars(metric, rows[:, _METRICS])]
        occ_len = self.occ_len[:n]
        if occ_len.any():
            cut = np.flatnonzero(occ_len)  # only the steps that added cells
            yield (entity_path("occupancy", root), col.time_columns(steps[cut], times[cut]),
                   [col.pairs(rr.Points2D.descriptor_positions(), self.occ[:self.no], occ_len[cut])])
        if m == 0:
            return
        idx = every if m == n else col.time_columns(steps[:m].copy(), times[:m].copy())
        pos = pos[:m]
        for i, name in enumerate(METRICS[1:], start=1):
            yield entity_path(name, root), idx, [col.scalars(metric, rows[:m, _METRICS + i])]
        arrows = force_arrows(rows[:m, _FORCES].reshape(-1, 2)).reshape(m, len(FORCES), 2)  # all four at once
        origins = col.pairs(rr.Arrows2D.descriptor_origins(), pos)  # the same column for the four entities
        for i, key in enumerate(FORCES):
            yield entity_path(key, root), idx, [origins, col.pairs(rr.Arrows2D.descriptor_vectors(), arrows[:, i])]
        yield entity_path("scan", root), idx, [col.rays2d(rr.LineStrips2D.descriptor_strips(), pos, self.ends[:m])]
        hit = self.hit[:m]
        hits = col.units(self.ends[:m])[hit].view(np.float32).reshape(-1, 2)  # a copy: the hit ends, in beam order
        yield entity_path("hits", root), idx, [col.pairs(rr.Points2D.descriptor_positions(), hits, hit.sum(axis=1))]

    def _heights(self, pos: np.ndarray) -> np.ndarray:
        """Height of the surface under each of the buffered positions (0 before the first surface).

        The runs of surfaces of one geometry (all of them, unless the grid changed) are looked up together:
        each position's pixel in its row's surface, in one gather from the stacked images."""
        z = np.zeros(pos.shape[0])
        s = self.surfaces
        k = 0
        while k < len(s):
            g = s[k][1]
            e = k + 1
            while e < len(s) and s[e][1] is g:
                e += 1
            first, end = s[k][0], (s[e][0] if e < len(s) else pos.shape[0])
            which = np.searchsorted([row for row, _, _ in s[k:e]], np.arange(first, end), side="right") - 1
            z[first:end] = g.heights_at(np.stack([q for _, _, q in s[k:e]]), pos[first:end], which)
            k = e
        return z


class FieldFrames:
    """Field images waiting to be sent, all of one :class:`~ebapf_sim.recording.style.FieldGeometry`.

    An image costs two copies when it comes (the potential, and the force at the arrow sub-grid); the
    quantisation, the arrows, the surfaces and the conversion to columns are done for all the waiting
    images together, at :meth:`batches` (stacked arrays: the same values, element by element, as one image
    at a time).

    Args:
        geometry: the images' sub-grids; ``u_max`` their colour range (J).
        potential, gradient, surface: the templates of the three entities' archetypes (their constant
            components: the image format and colour map, the arrow origins, ...).
    """

    def __init__(self, geometry: FieldGeometry, u_max: float, potential: Template, gradient: Template,
                 surface: Template):
        self.geometry, self.u_max = geometry, u_max
        self._potential, self._gradient, self._surface = potential, gradient, surface
        self._frames: list[tuple[int, float, int, np.ndarray, np.ndarray, np.ndarray]] = []

    def __len__(self) -> int:
        return len(self._frames)

    def add(self, step: int, time_s: float, row: int, image: FieldImage) -> None:
        """An image logged at ``step``, before the step buffer's row ``row`` (copies: the image is the
        controller's)."""
        g = self.geometry
        self._frames.append((step, time_s, row, image.u.copy(), g.arrow_samples(image.fx), g.arrow_samples(image.fy)))

    def batches(self, root: str, buffer: StepBuffer | None, with_surface: bool) -> list[Batch]:
        """The columns of every kept image (then forgotten); each image's surface goes to ``buffer``."""
        frames, self._frames = self._frames, []
        if not frames:
            return []
        g, k = self.geometry, len(frames)
        u = np.stack([f[3] for f in frames])
        q = np.rint(np.clip(u, 0.0, self.u_max) * (255.0 / self.u_max)).astype(np.uint8)  # pixel v: v * u_max / 255 J
        if buffer is not None:
            for (_, _, row, *_), qi in zip(frames, q, strict=True):
                buffer.set_surface(row, g, qi)
        vectors = g.arrow_vectors(np.stack([f[4] for f in frames]), np.stack([f[5] for f in frames]))
        index = [rr.TimeColumn("step", sequence=[f[0] for f in frames]),
                 rr.TimeColumn("sim_time", duration=nanoseconds([f[1] for f in frames]))]
        out = [(entity_path("potential", root), index, self._potential.columns(k, buffer=[qi.tobytes() for qi in q])),
               (entity_path("gradient", root), index,
                self._gradient.columns(k, vectors=(vectors.reshape(-1, 2), np.full(k, vectors.shape[1]))))]
        if with_surface:
            vertices = g.surface_vertices(q)
            lengths = np.full(k, vertices.shape[1])
            out.append((entity_path("surface", root), index,
                        self._surface.columns(k, vertex_positions=(vertices.reshape(-1, 3), lengths),
                                              vertex_colors=(g.surface_colours(q), lengths))))
        return out


class Rows:
    """Occasional rows of one entity (events, the sources), kept until the next batch.

    Args:
        entity: the entity path.
        template: the archetype every row logs; :meth:`add` gives the fields that change.
        extra: the name of one more component every row has, outside the archetype (an ``rr.AnyValues``
            component: the events' ``kind``), or ``None``.
    """

    def __init__(self, entity: str, template: Template, extra: str | None = None):
        self.entity, self._template, self._extra = entity, template, extra
        self._steps: list[int] = []
        self._times: list[float] = []
        self._fields: list[dict[str, Any]] = []

    def __len__(self) -> int:
        return len(self._steps)

    def add(self, step: int, time_s: float, **fields: Any) -> None:
        """One row: ``fields`` maps archetype field names to this row's value (a list when the row has
        several instances: the sources), and the ``extra`` component's name to its value. Every row of
        one entity gives the same fields."""
        self._steps.append(step)
        self._times.append(time_s)
        self._fields.append(fields)

    def batches(self) -> list[Batch]:
        """The kept rows as one ``send_columns`` batch (then forgotten)."""
        if not self._steps:
            return []
        steps, times, fields = self._steps, self._times, self._fields
        self._steps, self._times, self._fields = [], [], []
        n = len(steps)
        index = [rr.TimeColumn("step", sequence=steps), rr.TimeColumn("sim_time", duration=nanoseconds(times))]
        given: dict[str, Any] = {}
        for name in fields[0]:
            if name == self._extra:
                continue
            values = [f[name] for f in fields]
            if isinstance(values[0], list):  # several instances per row
                given[name] = ([v for row in values for v in row], np.array([len(v) for v in values], np.int32))
            else:
                given[name] = values
        columns = self._template.columns(n, **given)
        if self._extra is not None:
            columns += list(rr.AnyValues.columns(**{self._extra: [f[self._extra] for f in fields]}))
        return [(self.entity, index, columns)]
