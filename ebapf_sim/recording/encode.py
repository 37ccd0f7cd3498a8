"""The writer's side of a batch: what the episode kept (:mod:`ebapf_sim.recording.buffer`) turned into
``send_columns`` columns.

Each row holds exactly what logging it alone would have held (the same components, values and times);
only the chunks differ. Runs where the recording is written (:mod:`ebapf_sim.recording.writer`): in the
writer process, or in the episode's own process when the recording is written inline.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np
import pyarrow as pa
import rerun as rr

from ebapf_sim.recording import columns as col
from ebapf_sim.recording.buffer import _FORCES, _POS, _STEP, _TIME, Frames, Steps, metrics_of
from ebapf_sim.recording.buffer import Batch as HandOver
from ebapf_sim.recording.style import FORCES, METRICS, FieldGeometry, entity_path, force_arrows
from ebapf_sim.recording.template import Template

Batch = tuple[str, list[rr.TimeColumn], list[rr.ComponentColumn]]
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
    """What the hand-overs of a chunk's steps brought, kept as it came until the chunk's columns are built (see
    :class:`~ebapf_sim.recording.buffer.Batch`): the image groups, each with the chunk's row its rows count from,
    the step batches, the events, the sources' rows and clears, and the movers' positions."""

    def __init__(self) -> None:
        self.frames: list[tuple[Frames, int]] = []
        self.step_parts: list[Steps] = []
        self.events: list[tuple] = []
        self.sources: list[tuple] = []
        self.source_clears: list[tuple] = []
        self.movers: list[tuple] = []

    def add(self, b: HandOver, row: int) -> None:
        """A hand-over whose first step (if it has steps) is the chunk's row ``row``: the steps waiting before
        it. Its images' rows count from there too (an image comes before the row it was logged before)."""
        self.frames += [(f, row) for f in b.frames]
        if b.steps is not None:
            if self.step_parts and self.step_parts[-1].final_pose:
                raise ValueError("steps handed over after an episode's final pose")
            self.step_parts.append(b.steps)
        self.events += b.events
        self.sources += b.sources
        self.source_clears += b.source_clears
        self.movers += b.movers

    def frame_groups(self) -> list[Frames]:
        """The images, each run of one shape and colour range as one group, their rows the chunk's."""
        runs: list[list[tuple[Frames, int]]] = []
        for f, row in self.frames:
            if runs and (runs[-1][0][0].key, runs[-1][0][0].u_max) == (f.key, f.u_max):
                runs[-1].append((f, row))
            else:
                runs.append([(f, row)])
        return [Frames(run[0][0].key, run[0][0].u_max, np.concatenate([f.steps for f, _ in run]),
                       [t for f, _ in run for t in f.times], np.concatenate([f.rows + row for f, row in run]),
                       [u for f, _ in run for u in f.u], [a for f, _ in run for a in f.ax],
                       [a for f, _ in run for a in f.ay]) for run in runs]

    def steps(self) -> Steps | None:
        """The step batches as one (``None`` if there are none): their rows in order."""
        parts = self.step_parts
        if len(parts) <= 1:
            return parts[0] if parts else None
        return Steps(np.concatenate([p.rows for p in parts]), np.concatenate([p.ends for p in parts]),
                     np.concatenate([p.hit for p in parts]), np.concatenate([p.occ for p in parts]),
                     np.concatenate([p.occ_len for p in parts]), parts[-1].final_pose, parts[0].prev)


def nanoseconds(times_s: list[float] | np.ndarray) -> np.ndarray:
    """``sim_time`` values (s) as rerun's ``set_time`` turns them into nanoseconds (rounded), for the
    occasional rows: the same times as when each was logged on its own."""
    return np.array([round(1e9 * float(t)) for t in times_s], np.int64).astype("timedelta64[ns]")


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


def step_batches(steps: Steps, root: str, surfaces: Surfaces) -> Iterator[Batch]:
    """``(entity, indexes, columns)`` for every per-step entity of a batch of steps.

    Every array handed to rerun is a fresh copy (the column builders copy): rerun may keep a zero-copy
    reference to an array until it encodes the chunk on another thread. A final pose row (see
    :meth:`~ebapf_sim.recording.buffer.StepBuffer.append_pose`) is always the last row; it only has the pose,
    the path and the distance to the goal, so the other entities get one row fewer.
    """
    rows = steps.rows
    metrics = metrics_of(rows)
    n = rows.shape[0]
    m = n - 1 if steps.final_pose else n
    stamps, times = rows[:, _STEP].astype(np.int64), rows[:, _TIME].copy()
    pos = rows[:, _POS]
    every = col.time_columns(stamps, times)
    yield entity_path("robot", root), every, [col.pairs(rr.Points2D.descriptor_positions(), pos)]
    prev = np.vstack([pos[:1] if steps.prev is None else steps.prev[None], pos[:-1]])
    yield entity_path("path", root), every, [col.segments2d(rr.LineStrips2D.descriptor_strips(), prev, pos)]
    xyz = np.column_stack([pos, surfaces.heights(pos)])
    yield entity_path("surface_robot", root), every, [col.triples(rr.Points3D.descriptor_positions(), xyz)]
    metric = rr.Scalars.descriptor_scalars()
    yield entity_path(METRICS[0], root), every, [col.scalars(metric, metrics[:, 0])]
    occ_len = steps.occ_len
    if occ_len.any():
        cut = np.flatnonzero(occ_len)  # only the steps that added cells
        yield (entity_path("occupancy", root), col.time_columns(stamps[cut], times[cut]),
               [col.pairs(rr.Points2D.descriptor_positions(), steps.occ, occ_len[cut])])
    if m == 0:
        return
    idx = every if m == n else col.time_columns(stamps[:m].copy(), times[:m].copy())
    pos = pos[:m]
    for i, name in enumerate(METRICS[1:], start=1):
        yield entity_path(name, root), idx, [col.scalars(metric, metrics[:m, i])]
    arrows = force_arrows(rows[:m, _FORCES].reshape(-1, 2)).reshape(m, len(FORCES), 2)  # all four at once
    origins = col.pairs(rr.Arrows2D.descriptor_origins(), pos)  # the same column for the four entities
    for i, key in enumerate(FORCES):
        yield entity_path(key, root), idx, [origins, col.pairs(rr.Arrows2D.descriptor_vectors(), arrows[:, i])]
    ends = steps.ends[:m]
    yield entity_path("scan", root), idx, [col.rays2d(rr.LineStrips2D.descriptor_strips(), pos, ends)]
    hit = steps.hit[:m]
    hits = col.units(ends)[hit].view(np.float32).reshape(-1, 2)  # a copy: the hit ends, in beam order
    yield entity_path("hits", root), idx, [col.pairs(rr.Points2D.descriptor_positions(), hits, hit.sum(axis=1))]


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


def frame_batches(frames: Frames, t: FrameTemplates, root: str, surfaces: Surfaces | None,
                  with_surface: bool) -> list[Batch]:
    """The columns of a group of field images of one shape; each image's surface goes to ``surfaces``.

    The quantisation, the arrows and the surfaces of all the images are computed together (stacked arrays:
    the same values, element by element, as one image at a time)."""
    g, k = t.geometry, len(frames.steps)
    u = np.stack(frames.u)
    np.clip(u, 0.0, t.u_max, out=u)  # (in place: a fresh stack)
    u *= 255.0 / t.u_max
    q = np.rint(u, out=u).astype(np.uint8)  # pixel v: v * u_max / 255 J
    if surfaces is not None:
        for row, qi in zip(frames.rows, q, strict=True):
            surfaces.add(int(row), g, qi)
    vectors = g.arrow_vectors(np.stack(frames.ax), np.stack(frames.ay))
    index = [rr.TimeColumn("step", sequence=frames.steps),
             rr.TimeColumn("sim_time", duration=nanoseconds(frames.times))]
    out = [(entity_path("potential", root), index, t.potential.columns(k, buffer=[qi.tobytes() for qi in q])),
           (entity_path("gradient", root), index,
            t.gradient.columns(k, vectors=(col.pair_values(vectors.reshape(-1, 2)), np.full(k, vectors.shape[1]))))]
    if with_surface:
        vertices = g.surface_vertices(q)
        lengths = np.full(k, vertices.shape[1])
        out.append((entity_path("surface", root), index,
                    t.surface.columns(k, vertex_positions=(col.triple_values(vertices.reshape(-1, 3)), lengths),
                                      vertex_colors=(col.colours(g.surface_colours(q)), lengths))))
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
    index = [rr.TimeColumn("step", sequence=[r[0] for r in rows]),
             rr.TimeColumn("sim_time", duration=nanoseconds([r[1] for r in rows]))]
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
