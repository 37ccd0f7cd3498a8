"""The writer's side of a batch: what the episode kept (:mod:`ebapf_sim.recording.buffer`) turned into
``send_columns`` columns.

Each row holds exactly what logging it alone would have held (the same components, values and times);
only the chunks differ. Runs where the recording is written (:mod:`ebapf_sim.recording.writer`): in the
writer process, or in the episode's own process when the recording is written inline.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np
import pyarrow as pa
import rerun as rr

from ebapf_sim.recording import columns as col
from ebapf_sim.recording.buffer import _FORCES, _POS, _STEP, _TIME, Frames, Steps, metrics_of
from ebapf_sim.recording.buffer import Batch as HandOver
from ebapf_sim.recording.style import FORCES, METRICS, FieldGeometry, entity_path, force_arrows
from ebapf_sim.recording.template import Template

Batch = tuple[str, list[col.Column], list[col.Column]]
"""``(entity, index columns, component columns)``: the arguments of one ``send_columns`` call."""


def joined(pieces: list[tuple[list, list]]) -> tuple[list, list]:
    """The index and component columns of several ``send_columns`` calls of one entity, as those of one call
    (row after row, in order; every piece has the same columns)."""
    first_idx, first_cols = pieces[0]
    indexes = [col.Column(c.timeline_name(), pa.concat_arrays([p[0][i].as_arrow_array() for p in pieces]))
               for i, c in enumerate(first_idx)]
    columns = [col.Column(c.component_descriptor(), pa.concat_arrays([p[1][i].as_arrow_array() for p in pieces]))
               for i, c in enumerate(first_cols)]
    return indexes, columns


class Held:
    """What the hand-overs of a chunk's steps brought, until the chunk is sent: the per-step entities' columns
    (filled as each batch comes: :class:`StepColumns`), the field images' values (:func:`frame_values`), and
    the events, the sources' rows and clears and the movers' positions as they came (see
    :class:`~ebapf_sim.recording.buffer.Batch`)."""

    def __init__(self, root: str) -> None:
        self.steps = StepColumns(root)
        self.frames: list[FrameValues] = []
        self.events: list[tuple] = []
        self.sources: list[tuple] = []
        self.source_clears: list[tuple] = []
        self.movers: list[tuple] = []

    def add_rows(self, b: HandOver) -> None:
        """A hand-over's occasional rows."""
        self.events += b.events
        self.sources += b.sources
        self.source_clears += b.source_clears
        self.movers += b.movers

    def frame_runs(self) -> list[list[FrameValues]]:
        """The images in runs of one shape and colour range (one chunk per entity each)."""
        runs: list[list[FrameValues]] = []
        for f in self.frames:
            if runs and runs[-1][0].templates is f.templates:
                runs[-1].append(f)
            else:
                runs.append([f])
        return runs


def nanoseconds(times_s: list[float] | np.ndarray) -> np.ndarray:
    """``sim_time`` values (s) as rerun's ``set_time`` turns them into nanoseconds (rounded), for the
    occasional rows: the same times as when each was logged on its own."""
    return np.array([round(1e9 * float(t)) for t in times_s], np.int64).astype("timedelta64[ns]")


def _index(steps: Any, times_s: Any) -> list[col.Column]:
    """The index columns of occasional rows (images, events, the sources): what ``rr.TimeColumn("step",
    sequence=steps)`` and ``rr.TimeColumn("sim_time", duration=nanoseconds(times_s))`` give."""
    return col.index_columns(steps, nanoseconds(times_s).view(np.int64))


class Surfaces:
    """The potential surfaces (quantised images) under the rows of the step batch being filled: ``(first row,
    geometry, image)``; the next batch starts under the last one."""

    def __init__(self) -> None:
        self.items: list[tuple[int, FieldGeometry, np.ndarray]] = []

    def add(self, row: int, geometry: FieldGeometry, q: np.ndarray) -> None:
        self.items.append((row, geometry, q))

    def heights(self, pos: np.ndarray) -> np.ndarray:
        """Height of the surface under each position of the batch (0 before the first surface).

        The runs of surfaces of one geometry (all of them, unless the grid changed) are looked up together:
        each position's pixel in its row's surface, in one gather from the stacked images."""
        z = np.zeros(pos.shape[0])
        s = self.items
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

    def next_batch(self) -> None:
        if self.items:
            self.items = [(0, *self.items[-1][1:])]


class _Rows:
    """Rows of one shape and type in memory of arrow's own (see :func:`~ebapf_sim.recording.columns.owned`), grown
    as rows come: :attr:`view` to fill, :meth:`values` the first rows as a flat arrow array (no copy)."""

    def __init__(self, dtype: Any, shape: tuple[int, ...] = ()):
        self.dtype, self.shape, self.width = np.dtype(dtype), shape, int(np.prod(shape, dtype=np.int64))
        self.buf: pa.Buffer | None = None
        self.view = np.empty((0, *shape), self.dtype)

    def reserve(self, rows: int) -> None:
        if rows <= len(self.view):
            return
        cap = max(rows, 2 * len(self.view), 1024)
        buf = pa.allocate_buffer(cap * self.width * self.dtype.itemsize)
        view = np.frombuffer(buf, self.dtype).reshape(cap, *self.shape)
        view[:len(self.view)] = self.view
        self.buf, self.view = buf, view

    def values(self, rows: int) -> pa.Array:
        return col.flat(self.dtype, rows * self.width, self.buf)


_D_POINTS, _D_STRIPS = rr.Points2D.descriptor_positions(), rr.LineStrips2D.descriptor_strips()
_D_POINTS3, _D_SCALARS = rr.Points3D.descriptor_positions(), rr.Scalars.descriptor_scalars()
_D_ORIGINS, _D_VECTORS = rr.Arrows2D.descriptor_origins(), rr.Arrows2D.descriptor_vectors()


class StepColumns:
    """The per-step entities' columns of one chunk: each batch of steps (:meth:`add`) is worked out when it comes
    (on the writer's time, while the episode runs) into arrays of arrow's own memory, which :meth:`batches` only
    wraps when the chunk is sent (so that the chunk sent at the episode's end costs little there).

    Each row holds what logging it alone would have held. A final pose row (see
    :meth:`~ebapf_sim.recording.buffer.StepBuffer.append_pose`) is always the last row; it only has the pose, the
    path and the distance to the goal, so the other entities get one row fewer.
    """

    def __init__(self, root: str):
        self.root = root
        self.n = 0  # rows
        self.final_pose = False
        self._step, self._ns = _Rows(np.int64), _Rows(np.int64)
        self._pos, self._seg, self._xyz = _Rows(np.float32, (2,)), _Rows(np.float32, (2, 2)), _Rows(np.float32, (3,))
        self._metrics = [_Rows(np.float64) for _ in METRICS]
        self._arrows = [_Rows(np.float32, (2,)) for _ in FORCES]
        self._rays: _Rows | None = None  # (rays, 2 points, 2): each beam's strip
        self._occ: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []  # steps, ns, cells, lengths
        self._hits: list[tuple[np.ndarray, np.ndarray]] = []  # the hit ends, how many at each row

    def add(self, steps: Steps, surfaces: Surfaces) -> None:
        """A batch of steps (in order), under the surfaces of ``surfaces`` (its rows the batch's)."""
        if self.final_pose:
            raise ValueError("steps handed over after an episode's final pose")
        rows = steps.rows
        n = rows.shape[0]
        m = n - 1 if steps.final_pose else n
        k, rays = self.n, steps.ends.shape[1]
        if self._rays is None:
            self._rays = _Rows(np.float32, (rays, 2, 2))
        for r in (self._step, self._ns, self._pos, self._seg, self._xyz, *self._metrics, *self._arrows, self._rays):
            r.reserve(k + n)
        stamps = rows[:, _STEP].astype(np.int64)
        ns = col.sim_ns(rows[:, _TIME])
        self._step.view[k:k + n], self._ns.view[k:k + n] = stamps, ns
        pos = rows[:, _POS]
        self._pos.view[k:k + n] = pos
        seg = self._seg.view[k:k + n]  # the path: one segment per step, from the position before
        seg[0, 0] = pos[0] if steps.prev is None else steps.prev
        seg[1:, 0], seg[:, 1] = pos[:-1], pos
        xyz = self._xyz.view[k:k + n]
        xyz[:, :2], xyz[:, 2] = pos, surfaces.heights(pos)
        metrics = metrics_of(rows)
        for i, r in enumerate(self._metrics):
            r.view[k:k + n] = metrics[:, i]
        arrows = force_arrows(rows[:m, _FORCES].reshape(-1, 2)).reshape(m, len(FORCES), 2)  # all four at once
        for i, r in enumerate(self._arrows):
            r.view[k:k + m] = arrows[:, i]
        ends = col.units(steps.ends[:m])  # each beam's end point as one unit
        beams = self._rays.view[k:k + m].view(np.uint64)[..., 0]  # (start, end) of each beam, as units
        beams[:, :, 0] = col.units(np.ascontiguousarray(pos[:m], dtype=np.float32))[:, None]
        beams[:, :, 1] = ends
        hit = steps.hit[:m]
        self._hits.append((ends[hit].view(np.float32).reshape(-1, 2), hit.sum(axis=1)))  # in beam order
        if steps.occ_len.any():
            cut = np.flatnonzero(steps.occ_len)  # only the steps that added cells
            self._occ.append((stamps[cut], ns[cut], steps.occ, steps.occ_len[cut]))
        self.n, self.final_pose = k + n, steps.final_pose

    def batches(self) -> Iterator[Batch]:
        """``(entity, indexes, columns)`` for every per-step entity (nothing when no steps came)."""
        n, root = self.n, self.root
        if not n:
            return
        m = n - 1 if self.final_pose else n
        every = [col.Column("step", self._step.values(n)), col.Column("sim_time", col.durations(self._ns.values(n)))]
        yield entity_path("robot", root), every, [col.pairs(_D_POINTS, self._pos.values(n))]
        yield entity_path("path", root), every, [col.segments(_D_STRIPS, self._seg.values(n))]
        yield entity_path("surface_robot", root), every, [col.triples(_D_POINTS3, self._xyz.values(n))]
        yield entity_path(METRICS[0], root), every, [col.scalars(_D_SCALARS, self._metrics[0].values(n))]
        if self._occ:
            stamps, ns, cells, lengths = (np.concatenate(parts) for parts in zip(*self._occ, strict=True))
            yield entity_path("occupancy", root), col.index_columns(stamps, ns), [col.pairs(_D_POINTS, cells, lengths)]
        if m == 0:
            return
        idx = every if m == n else [col.Column(c.timeline_name(), c.as_arrow_array().slice(0, m)) for c in every]
        for i, name in enumerate(METRICS[1:], start=1):
            yield entity_path(name, root), idx, [col.scalars(_D_SCALARS, self._metrics[i].values(m))]
        origins = col.pairs(_D_ORIGINS, self._pos.values(m))  # the same column for the four entities
        for key, r in zip(FORCES, self._arrows, strict=True):
            yield entity_path(key, root), idx, [origins, col.pairs(_D_VECTORS, r.values(m))]
        rays = self._rays.shape[0]
        yield entity_path("scan", root), idx, [col.rays(_D_STRIPS, self._rays.values(m), m, rays)]
        hits, counts = (np.concatenate(parts) for parts in zip(*self._hits, strict=True))
        yield entity_path("hits", root), idx, [col.pairs(_D_POINTS, hits, counts)]


class FrameTemplates:
    """What every field image of one shape shares (format, colour range, arrow origins), converted once."""

    def __init__(self, geometry: FieldGeometry, u_max: float):
        g = self.geometry = geometry
        self.u_max = u_max
        q = np.zeros(g.shape, np.uint8)
        self.potential = Template(rr.DepthImage(q, meter=255.0 / u_max, colormap="viridis", depth_range=[0, 255],
                                                draw_order=-20))
        self.gradient = Template(rr.Arrows2D(origins=g.arrow_origins, vectors=g.arrow_origins))
        self.surface = Template(rr.Mesh3D.from_fields(vertex_positions=g.surface_vertices(q),
                                                      vertex_colors=g.surface_colours(q)))


@dataclass
class FrameValues:
    """A group of field images worked out when it came (:func:`frame_values`): their steps and times, quantised
    potentials ``q`` ``(k, ny, nx)``, arrows ``(k, a, 2)`` and, for a 3D surface, its vertices ``(k, v, 3)`` and
    packed colours ``(k * v,)``; ``templates`` those of their shape."""

    templates: FrameTemplates
    steps: np.ndarray
    times: list[float]
    q: np.ndarray
    vectors: np.ndarray
    vertices: np.ndarray | None
    colours: np.ndarray | None


def frame_values(frames: Frames, t: FrameTemplates, surfaces: Surfaces | None, with_surface: bool) -> FrameValues:
    """The values of a group of field images of one shape; each image's surface goes to ``surfaces`` (under the
    rows it was logged before).

    The quantisation, the arrows and the surfaces of all the images are computed together (stacked arrays:
    the same values, element by element, as one image at a time)."""
    g = t.geometry
    u = np.stack(frames.u)
    np.clip(u, 0.0, t.u_max, out=u)  # (in place: a fresh stack)
    u *= 255.0 / t.u_max
    q = np.rint(u, out=u).astype(np.uint8)  # pixel v: v * u_max / 255 J
    if surfaces is not None:
        for row, qi in zip(frames.rows, q, strict=True):
            surfaces.add(int(row), g, qi)
    vectors = g.arrow_vectors(np.stack(frames.ax), np.stack(frames.ay))
    return FrameValues(t, frames.steps, list(frames.times), q, vectors, g.surface_vertices(q) if with_surface else None,
                       g.surface_colours(q) if with_surface else None)


def frame_batches(run: list[FrameValues], root: str) -> list[Batch]:
    """The columns of a run of field-image groups of one shape (one chunk per entity)."""
    t = run[0].templates
    steps = np.concatenate([f.steps for f in run])
    k = len(steps)
    index = _index(steps, [x for f in run for x in f.times])
    vectors = np.concatenate([f.vectors for f in run])
    out = [(entity_path("potential", root), index,
            t.potential.columns(k, buffer=[qi.tobytes() for f in run for qi in f.q])),
           (entity_path("gradient", root), index,
            t.gradient.columns(k, vectors=(col.pair_values(vectors.reshape(-1, 2)), np.full(k, vectors.shape[1]))))]
    if run[0].vertices is not None:
        vertices = np.concatenate([f.vertices for f in run])
        lengths = np.full(k, vertices.shape[1])
        out.append((entity_path("surface", root), index,
                    t.surface.columns(k, vertex_positions=(col.triple_values(vertices.reshape(-1, 3)), lengths),
                                      vertex_colors=(col.colours(np.concatenate([f.colours for f in run])),
                                                     lengths))))
    return out


def row_batch(entity: str, template: Template, rows: list[tuple], extra: str | None = None) -> list[Batch]:
    """Occasional rows of one entity (events, the sources) as one ``send_columns`` batch.

    Args:
        rows: ``(step, time_s, fields)``: ``fields`` maps archetype field names to the row's value (a list
            when the row has several instances: the sources), and the ``extra`` component's name to its
            value. Every row of one entity gives the same fields.
        extra: the name of one more component every row has, outside the archetype (an ``rr.AnyValues``
            component: the events' ``kind``), or ``None``.
    """
    if not rows:
        return []
    n = len(rows)
    fields = [r[2] for r in rows]
    index = _index([r[0] for r in rows], [r[1] for r in rows])
    given: dict[str, Any] = {}
    for name in fields[0]:
        if name == extra:
            continue
        values = [f[name] for f in fields]
        if isinstance(values[0], list):  # several instances per row
            given[name] = ([v for row in values for v in row], np.array([len(v) for v in values], np.int32))
        else:
            given[name] = values
    columns = template.columns(n, **given)
    if extra is not None:
        columns += list(rr.AnyValues.columns(**{extra: [f[extra] for f in fields]}))
    return [(entity, index, columns)]
