"""``send_columns`` columns built straight from numpy arrays, for the large per-step batches.

rerun's ``Archetype.columns(...)`` converts and checks every field through its component batch classes on
every call: about 0.1 ms per entity, and 0.8 ms for the 72,000 end points of a batch's rays, most of the cost
of a batch. The functions here build the same arrow arrays (the types are taken from those batch classes
once, at import) from arrays the caller has already shaped: float32 positions and vectors, float64
scalars. ``tests/test_recording_template.py`` checks that every column equals rerun's own, value and type.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pyarrow as pa
import rerun as rr

__all__ = ["ArrowBatch", "Column", "colours", "durations", "flat", "index_columns", "owned", "pair_values", "pairs",
           "polylines2d", "rays", "scalars", "segments", "sim_ns", "time_columns", "triple_values", "triples", "units"]

_PAIR = rr.components.Position2DBatch([(0.0, 0.0)]).as_arrow_array().type  # also Vector2D's
_TRIPLE = rr.components.Position3DBatch([(0.0, 0.0, 0.0)]).as_arrow_array().type
_STRIP = rr.components.LineStrip2DBatch([]).as_arrow_array().type
_ARROW = {np.dtype(t): pa.from_numpy_dtype(np.dtype(t))
          for t in (np.float32, np.float64, np.int32, np.int64, np.uint32)}
_DURATION = pa.duration("ns")


class ArrowBatch:
    """A ready arrow array where rerun expects a component batch (it only asks for ``as_arrow_array``)."""

    __slots__ = ("_array",)

    def __init__(self, array: pa.Array):
        self._array = array

    def as_arrow_array(self) -> pa.Array:
        return self._array


class Column:
    """A ``send_columns`` index or component column, its arrow array built: what ``send_columns`` asks of a
    column is its timeline name (an index) or descriptor (a component) and its arrow array; building rerun's own
    ``TimeColumn`` and ``ComponentColumn`` only to ask them costs 10-25 us each, a few hundred a chunk."""

    __slots__ = ("_array", "_name")

    def __init__(self, name: Any, array: pa.Array):
        self._name, self._array = name, array

    def timeline_name(self) -> Any:
        return self._name

    def component_descriptor(self) -> Any:
        return self._name

    def as_arrow_array(self) -> pa.Array:
        return self._array


def owned(values: np.ndarray, dtype: Any) -> pa.Array:
    """``values`` (flattened, as ``dtype``) copied into memory of arrow's own: an array whose release does not
    take the GIL (rerun releases the arrays it was given on its own threads; one backed by numpy memory must
    take the GIL to let the numpy array go, stalling the writer's Python thread each time)."""
    flat = np.asarray(values).reshape(-1)
    dt = np.dtype(dtype)
    buf = pa.allocate_buffer(flat.size * dt.itemsize)
    np.frombuffer(buf, dtype=dt)[:] = flat
    return pa.Array.from_buffers(_ARROW[dt], flat.size, [None, buf])


def flat(dtype: Any, count: int, buf: pa.Buffer) -> pa.Array:
    """The first ``count`` values of ``dtype`` in ``buf`` (arrow's own memory) as an arrow array (no copy)."""
    return pa.Array.from_buffers(_ARROW[np.dtype(dtype)], count, [None, buf])


def durations(ns: pa.Array | np.ndarray) -> pa.Array:
    """int64 nanoseconds as a ``sim_time`` duration array (numpy values are copied: :func:`owned`)."""
    return (ns if isinstance(ns, pa.Array) else owned(ns, np.int64)).view(_DURATION)


def _fixed(values: np.ndarray | pa.Array, typ: pa.DataType) -> pa.Array:
    """``(n, k)`` values as a fixed-size-list array of type ``typ`` (float32): a copy of numpy ``values``, or flat
    float32 arrow values as they are."""
    return pa.FixedSizeListArray.from_arrays(values if isinstance(values, pa.Array) else owned(values, np.float32),
                                             type=typ)


def pair_values(xy: np.ndarray) -> pa.Array:
    """``(n, 2)`` values as the instances of a 2D position or vector component (``Position2DBatch(xy)``'s array)."""
    return _fixed(xy, _PAIR)


def triple_values(xyz: np.ndarray) -> pa.Array:
    """``(n, 3)`` values as the instances of a 3D position component (``Position3DBatch(xyz)``'s array)."""
    return _fixed(xyz, _TRIPLE)


def colours(rgba: np.ndarray) -> pa.Array:
    """Packed ``0xRRGGBBAA`` colours (uint32) as the instances of a colour component (``ColorBatch(rgba)``'s)."""
    return owned(rgba, np.uint32)


def _column(descriptor: Any, array: pa.Array, lengths: np.ndarray | None) -> Column:
    """One component column: ``array``'s instances split into rows of ``lengths`` (``None``: one per row), as
    rerun's ``ComponentColumn`` gives it to ``send_columns`` (a list array with the default field)."""
    return Column(descriptor, pa.ListArray.from_arrays(offsets_of(len(array), lengths), array))


def offsets_of(n: int, lengths: np.ndarray | None) -> pa.Array:
    """The int32 offsets (with the leading 0, arrow's own memory) of rows of ``lengths`` instances (``None``:
    ``n`` rows of one)."""
    if lengths is None:
        return owned(np.arange(n + 1), np.int32)
    offsets = np.zeros(len(lengths) + 1, np.int32)
    np.cumsum(lengths, out=offsets[1:])
    return owned(offsets, np.int32)


def sim_ns(times: np.ndarray) -> np.ndarray:
    """Per-step ``sim_time`` values (s) as int64 nanoseconds, as ``rr.TimeColumn("sim_time", duration=times)`` turns
    them (truncated)."""
    return (np.asarray(times) * 1e9).astype("timedelta64[ns]").view(np.int64)


def index_columns(steps: Any, ns: np.ndarray | pa.Array) -> list[Column]:
    """The ``step`` and ``sim_time`` index columns of rows at ``steps`` and ``ns`` (int64 nanoseconds), in arrow's own
    memory (numpy values are copied: see :func:`owned`)."""
    return [Column("step", owned(np.asarray(steps, np.int64), np.int64)), Column("sim_time", durations(ns))]


def time_columns(steps: np.ndarray, times: np.ndarray) -> list[Column]:
    """The ``step`` and ``sim_time`` index columns (``times`` in seconds): the arrays ``rr.TimeColumn("step",
    sequence=steps)`` and ``rr.TimeColumn("sim_time", duration=times)`` give."""
    return index_columns(steps, sim_ns(times))


def pairs(descriptor: Any, xy: np.ndarray | pa.Array, lengths: np.ndarray | None = None) -> Column:
    """2D positions or vectors ``(n, 2)`` (``Points2D:positions``, ``Arrows2D:vectors``, ...; or their flat float32
    arrow values), split into rows of ``lengths`` (``None``: one per row)."""
    return _column(descriptor, _fixed(xy, _PAIR), lengths)


def triples(descriptor: Any, xyz: np.ndarray | pa.Array) -> Column:
    """3D positions ``(n, 3)`` (or their flat float32 arrow values), one per row (``Points3D:positions``)."""
    return _column(descriptor, _fixed(xyz, _TRIPLE), None)


def scalars(descriptor: Any, values: np.ndarray | pa.Array) -> Column:
    """One float64 scalar per row (``Scalars:scalars``; numpy values are copied)."""
    return _column(descriptor, values if isinstance(values, pa.Array) else owned(values, np.float64), None)


def segments(descriptor: Any, points: pa.Array) -> Column:
    """Two-point line strips, one per row (``LineStrips2D:strips``), from their points' flat float32 values (4 a
    row: start x, y, end x, y)."""
    return _column(descriptor, _strips(points), None)


def units(points: np.ndarray) -> np.ndarray:
    """float32 points ``(..., 2)`` (C-contiguous) viewed as one 8-byte unit each ``(...)``, and back with
    ``.view(np.float32)``: a bit copy, no conversion. numpy moves arrays whose last axis holds 2 elements
    5-10x slower than whole units, and a batch has 72,000 beam end points to copy and pick from."""
    return points.view(np.uint64)[..., 0]


def rays(descriptor: Any, points: pa.Array, n: int, beams: int) -> Column:
    """Row ``i`` of ``n`` holds ``beams`` two-point strips (``LineStrips2D:strips``), from their points' flat
    float32 values (row after row, beam after beam: start x, y, end x, y)."""
    offsets = owned(np.arange(0, n * beams + 1, beams), np.int32)
    return Column(descriptor, pa.ListArray.from_arrays(offsets, _strips(points)))


def polylines2d(descriptor: Any, lines: list[np.ndarray]) -> rr.DescribedComponentBatch:
    """Line strips of any lengths (``(k_i, 2)`` each), as one component batch (``LineStrips2D:strips``): the
    obstacles' outlines, logged once, without converting each polygon (0.7 ms for 50 of them)."""
    lengths = np.array([len(line) for line in lines], np.int32)
    offsets = np.zeros(lengths.shape[0] + 1, np.int32)
    np.cumsum(lengths, out=offsets[1:])
    values = np.concatenate(lines) if lines else np.zeros((0, 2))
    strips = pa.ListArray.from_arrays(pa.array(offsets), _fixed(values, _PAIR), type=_STRIP)
    return rr.DescribedComponentBatch(ArrowBatch(strips), descriptor)


def _strips(points: pa.Array) -> pa.Array:
    """Two-point strips from their points' flat float32 values (4 a strip)."""
    m = len(points) // 4
    return pa.ListArray.from_arrays(owned(np.arange(0, 2 * m + 1, 2), np.int32), _fixed(points, _PAIR), type=_STRIP)
