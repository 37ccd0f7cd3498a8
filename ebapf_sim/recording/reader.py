"""Reading ``.rrd`` files written by the recorder back into numpy arrays (tests, goldens, tools)."""

from __future__ import annotations

import os
import re
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
from rerun.chunk import RrdReader

from ebapf_sim.recording.style import METRICS, entity_path


class RecordingReadError(ValueError):
    """A file :func:`read_recording` cannot read as a recording, or one with no episode at the entity root asked
    for (the message is one line naming the file)."""


@dataclass(frozen=True, slots=True)
class RecordingData:
    """What :func:`read_recording` returns.

    Attributes:
        steps: the ``step`` of every robot pose (int64), ascending.
        sim_time: ``sim_time`` of those rows (s).
        positions: robot positions ``(N, 2)``, float32 (exactly ``trajectory.astype(float32)``;
            the final pose is included when it is known: goal reached or timeout).
        metrics: name -> values aligned with ``steps`` (NaN where a metric has no row, e.g. the
            speed at the final pose).
        events: ``{"step", "sim_time", "kind", "level", "text"}`` per event, in step order.
        properties: property name (``run``, ``params``, ``result``) -> dict of values.
    """

    steps: np.ndarray
    sim_time: np.ndarray
    positions: np.ndarray
    metrics: dict[str, np.ndarray]
    events: list[dict[str, Any]]
    properties: dict[str, dict[str, Any]]


def read_recording(path: str | os.PathLike, entity_root: str = "") -> RecordingData:
    """Read an ``.rrd`` written by :class:`RerunRecorder` back into numpy arrays.

    Args:
        path: the file.
        entity_root: the root of the episode to read: ``""`` for a file of one robot, ``robots/K`` for robot ``K``
            of a ``[[robots]]`` world, the controller's name (``apf``, ``apf/robots/K``) in an ``ebapf compare``
            file (:class:`SharedRecording`).

    Raises:
        RecordingReadError: the file is missing, not a recording or cut short where rerun cannot read it, or
            holds no episode at ``entity_root`` (the message lists the roots it has).
    """
    root = entity_root.strip("/")
    file = Path(os.fspath(path))
    if not file.is_file():
        raise RecordingReadError(f"{file}: {'no such file' if not file.exists() else 'not a file'}")
    try:
        with warnings.catch_warnings():  # a file cut short: read what it has, or say it cannot be read
            warnings.filterwarnings("ignore", message="RRD file has no footer")
            reader = RrdReader(str(file))
        return _read(reader, root, file)
    except RecordingReadError:
        raise
    except (ValueError, RuntimeError, OSError) as exc:
        raise RecordingReadError(f"{file}: cannot read it as a recording ({' '.join(str(exc).split())[:160]})"
                                 ) from None


def _read(reader: RrdReader, root: str, file: Path) -> RecordingData:
    steps, times, rows = read_component(reader, entity_path("robot", root), "Points2D:positions")
    properties = _read_properties(reader, root)
    if not len(steps) and not properties:
        roots = sorted(_roots(reader))
        raise RecordingReadError(f"{file}: no episode under the entity root {root!r}; its roots: "
                                 f"{', '.join(map(repr, roots)) or 'none'}")
    positions = (np.stack([r.reshape(-1, 2)[0] for r in rows]).astype(np.float32) if rows
                 else np.empty((0, 2), np.float32))
    index = {int(s): i for i, s in enumerate(steps)}
    metrics = {}
    for name in METRICS:
        m_steps, _, m_rows = read_component(reader, entity_path(name, root), "Scalars:scalars")
        values = np.full(len(steps), np.nan)
        for s, v in zip(m_steps, m_rows, strict=True):
            if int(s) in index and v.size:
                values[index[int(s)]] = float(v.reshape(-1)[0])
        metrics[name] = values
    return RecordingData(steps=steps, sim_time=times, positions=positions, metrics=metrics,
                         events=_read_events(reader, entity_path("events", root)), properties=properties)


def _roots(reader: RrdReader) -> set[str]:
    """The entity roots of the episodes in a file: those with a robot drawn below them."""
    roots = set()
    for path in {ch.entity_path for ch in reader.stream()}:
        if path.endswith("/robot"):
            roots.add(path[:-len("robot")].strip("/"))
        elif re.fullmatch(r".*/robots/\d+", path):
            roots.add(path.strip("/"))
    return roots


def read_component(reader: RrdReader | str | os.PathLike, entity: str, component: str,
                   ) -> tuple[np.ndarray, np.ndarray, list[Any]]:
    """``(steps, sim_time_s, rows)`` of one temporal component, sorted by step (stable).

    Args:
        reader: an ``RrdReader`` or a path.
        entity: absolute entity path, e.g. ``"/robot"``.
        component: ``Archetype:field``, e.g. ``"Points2D:positions"``.

    Returns:
        Steps (int64), ``sim_time`` (s) and one value per row: a numpy array for numeric list
        components (e.g. ``(k, 2)`` for positions), else the Python value of the row.
    """
    if not isinstance(reader, RrdReader):
        reader = RrdReader(str(reader))
    steps, times, rows = [], [], []
    for ch in reader.stream().filter(content=entity, components=component):
        if ch.is_static:
            continue
        rb = ch.to_record_batch()
        if component not in rb.schema.names:
            continue
        steps.append(rb.column("step").to_numpy())
        times.append(rb.column("sim_time").cast(pa.int64()).to_numpy())
        rows.extend(_rows(rb.column(component)))
    if not steps:
        return np.empty(0, np.int64), np.empty(0), []
    s = np.concatenate(steps).astype(np.int64)
    t = np.concatenate(times) / 1e9
    order = np.argsort(s, kind="stable")
    return s[order], t[order], [rows[k] for k in order]


def _rows(col: pa.Array | pa.ChunkedArray) -> list[Any]:
    """Each row of a component column: a numpy array for numeric lists, else the Python value."""
    if isinstance(col, pa.ChunkedArray):
        col = pa.concat_arrays(col.chunks)
    if pa.types.is_list(col.type) and pa.types.is_floating(col.type.value_type):
        flat = col.values.to_numpy(zero_copy_only=False)
        off = col.offsets.to_numpy()
        return [flat[off[i]:off[i + 1]] for i in range(len(col))]
    if pa.types.is_list(col.type) and pa.types.is_fixed_size_list(col.type.value_type):
        inner = col.values
        width = inner.type.list_size
        flat = inner.values.to_numpy(zero_copy_only=False).reshape(-1, width)
        off = col.offsets.to_numpy()
        return [flat[off[i]:off[i + 1]] for i in range(len(col))]
    return col.to_pylist()


def _read_events(reader: RrdReader, entity: str) -> list[dict[str, Any]]:
    out = []
    for ch in reader.stream().filter(content=entity):
        rb = ch.to_record_batch()
        if "TextLog:text" not in rb.schema.names or "step" not in rb.schema.names:
            continue
        cols = {name: rb.column(name).to_pylist() for name in ("step", "TextLog:text", "TextLog:level", "kind")
                if name in rb.schema.names}
        sim = rb.column("sim_time").cast(pa.int64()).to_numpy() / 1e9
        for i in range(rb.num_rows):
            out.append({"step": int(cols["step"][i]), "sim_time": float(sim[i]),
                        "kind": _first(cols.get("kind", [None] * rb.num_rows)[i]),
                        "level": _first(cols.get("TextLog:level", [None] * rb.num_rows)[i]),
                        "text": _first(cols["TextLog:text"][i])})
    out.sort(key=lambda e: e["step"])
    return out


def _read_properties(reader: RrdReader, root: str) -> dict[str, dict[str, Any]]:
    prefix = "/__properties/"
    props: dict[str, dict[str, Any]] = {}
    for ch in reader.stream().filter(is_static=True):
        path = ch.entity_path
        if not path.startswith(prefix):
            continue
        name = path[len(prefix):].replace("\\", "")
        if root:
            if not name.startswith(root + "."):
                continue
            name = name[len(root) + 1:]
        if "." in name:  # another root's (root "a" is not "a.b")
            continue
        rb = ch.to_record_batch()
        props[name] = {c: _first(rb.column(c).to_pylist()[-1]) for c in rb.schema.names
                       if not c.startswith("rerun.")}
    return props


def _first(value: Any) -> Any:
    while isinstance(value, list) and len(value) == 1:
        value = value[0]
    return value
