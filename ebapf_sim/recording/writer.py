"""Where a recording is written: the rerun streams, their files, and everything logged into them.

A :class:`Writer` holds the open streams of one process, each a :class:`_Stream` (a ``rr.RecordingStream``
and the :class:`~ebapf_sim.recording.sink.FileSink` it writes into) with one :class:`_Root` per entity root
recorded into it (an episode, a robot of a ``[[robots]]`` world, a controller of ``ebapf compare``). Its
methods are the messages a :class:`~ebapf_sim.recording.recorder.RerunRecorder` sends (see
:mod:`ebapf_sim.recording.channel`): ``open``, ``scene``, ``begin``, ``batch``, ``prop``, ``blueprint`` and
``close``. It runs in the writer process (:mod:`ebapf_sim.recording.serve`), or in the episode's process
when the recording is written inline; the file is the same.

A write error (a full disk) or a failure of the writer itself is reported once through ``report(kind, sid,
info)``: ``("error", sid, (errno, strerror))`` when the file cannot be written, ``("failed", sid, text)`` when
the writer failed, and ``("closed", sid, None | error | failure)`` when :meth:`Writer.close` is done. A stream
with an error takes no more data; closing it removes its file.
"""

from __future__ import annotations

import contextlib
import functools
import traceback
from collections import OrderedDict
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import rerun as rr

from ebapf_sim.recording import columns as col
from ebapf_sim.recording import encode
from ebapf_sim.recording.blueprint import build_blueprint
from ebapf_sim.recording.buffer import Batch
from ebapf_sim.recording.sink import FileSink, RecordingWriteError
from ebapf_sim.recording.style import (
    APP_ID,
    C_BOUNDS,
    C_CONTROLLER,
    C_FORCE,
    C_GOAL,
    C_GRADIENT,
    C_HIT,
    C_METRIC,
    C_MOVER,
    C_OBSTACLE,
    C_OCCUPIED,
    C_RAY,
    C_SOURCE,
    C_START,
    FLEET_ROOT,
    FLIPPED,
    FORCES,
    METRIC_LABELS,
    METRICS,
    FieldGeometry,
    entity_path,
    join_path,
)
from ebapf_sim.recording.template import Template

FLUSH_NUM_ROWS = 256
"""Rows the stream's batcher holds before it writes a chunk (see :func:`new_stream`)."""
CHUNK_STEPS = 1000
"""Steps whose columns are joined into one chunk per entity (fewer, larger chunks: rerun's cost, the file's
size and its footer index, held in memory until the file is closed, grow with the number of chunks)."""
_EVENT_LEVELS = {"equilibrium": rr.TextLogLevel.WARN, "contact": rr.TextLogLevel.ERROR,
                 "gave_up": rr.TextLogLevel.WARN, "timeout": rr.TextLogLevel.WARN,
                 "interrupted": rr.TextLogLevel.WARN}
# the occasional entities' constant parts, converted once (see ebapf_sim.recording.template)
_T_SOURCES = Template(rr.Points2D([(0.0, 0.0)], radii=0.12, colors=[C_SOURCE], draw_order=35, labels=[""]))
_T_SOURCE_RADII = Template(rr.Ellipses2D(centers=[(0.0, 0.0)], half_sizes=[(1.0, 1.0)], line_radii=0.015,
                                         colors=[C_SOURCE], draw_order=35))
_T_CLEAR = Template(rr.Clear(recursive=True))
_T_EVENT = Template(rr.TextLog("", level=rr.TextLogLevel.INFO))  # an event row: this, and its kind (AnyValues)
_Y_UP = rr.Transform3D(scale=[1.0, -1.0, 1.0])  # logged static on the 2D view's top entities: the world y-up
_SCENES_KEPT = 4

Report = Callable[[str, int, Any], None]


def new_stream(recording_id: str) -> rr.RecordingStream:
    """An explicit stream with deterministic chunking and no wall-clock timeline.

    The batcher flushes on size or on :data:`FLUSH_NUM_ROWS` rows, never on a timer (a timer makes
    the chunking depend on wall-clock time). The row limit bounds memory: small rows (sources,
    events) are undercounted by the byte threshold and would otherwise pile up in the batcher.
    """
    config = rr.ChunkBatcherConfig(flush_tick=1e6, flush_num_rows=FLUSH_NUM_ROWS)
    stream = rr.RecordingStream(APP_ID, recording_id=recording_id, batcher_config=config)
    stream.set_log_time_enabled(False)
    return stream


@functools.lru_cache(maxsize=256)
def styled(archetype: type, **fields: Any) -> tuple:
    """``archetype.from_fields(**fields)``'s component batches, converted once per process for each set of values
    (hashable: tuples where rerun takes lists). The per-step entities' static styles are the same from one episode
    to the next, and building an archetype costs 0.1-0.2 ms (a recording logs twenty of them)."""
    return tuple(archetype.from_fields(**fields).as_component_batches())


def properties(values: dict[str, Any]) -> rr.AnyValues:
    """Recording properties (plain values: see :func:`~ebapf_sim.recording.buffer.plain`) as ``AnyValues``, each
    value typed here: rerun drops an empty string it has no type for yet in this process, so that a property
    such as ``run.entity_root = ""`` would be in the file or not depending on what the writer recorded before."""
    return rr.AnyValues(**{k: pa.array([v]) for k, v in values.items()})


class Writer:
    """The open streams of this process, addressed by the ids their recorders gave them."""

    def __init__(self, report: Report):
        self.report = report
        self._streams: dict[int, _Stream] = {}
        self._scenes: OrderedDict[int, dict[str, Any]] = OrderedDict()  # the last few worlds recorded

    def open(self, sid: int, path: str, recording_id: str, name: str | None, blueprint: tuple | None) -> None:
        """A new stream writing ``path`` (created by the recorder), with an embedded blueprint
        (``build_blueprint`` arguments ``(roots, bounds, view, trail_map)``) and a recording name."""
        s = self._streams[sid] = _Stream(sid, Path(path), recording_id)
        s.run(self.report, s.open, name, blueprint)

    def scene(self, key: int, scene: dict[str, Any]) -> None:
        """A world's drawing (:func:`~ebapf_sim.recording.buffer.scene_of`), kept for the ``begin`` that names it."""
        self._scenes[key] = scene
        self._scenes.move_to_end(key)
        while len(self._scenes) > _SCENES_KEPT:
            self._scenes.popitem(last=False)

    def begin(self, sid: int, root: str, key: int, meta: dict[str, Any]) -> None:
        """A root's properties and static world (see :class:`_Root`)."""
        s = self._streams[sid]
        s.run(self.report, s.begin, root, self._scenes[key], meta)

    def batch(self, sid: int, root: str, batch: Batch) -> None:
        s = self._streams[sid]
        r = s.roots.get(root)
        if r is not None:  # (a root whose begin failed has none)
            s.run(self.report, r.batch, batch)

    def prop(self, sid: int, name: str, values: dict[str, Any]) -> None:
        s = self._streams[sid]
        s.run(self.report, lambda: s.stream.send_property(name, properties(values)))

    def blueprint(self, sid: int, spec: tuple) -> None:
        s = self._streams[sid]
        s.run(self.report, lambda: s.stream.send_blueprint(build_blueprint(*spec[:3], trail_map=spec[3])))

    def close(self, sid: int, remove: bool = False) -> None:
        """Finalise the file (or remove it: ``remove``, an error) and report ``closed``."""
        s = self._streams.pop(sid, None)
        self.report("closed", sid, ("failed", f"no stream {sid} is open") if s is None else s.close(remove))

    def close_all(self) -> None:
        """Finalise every stream still open (the recorders' process has gone: keep what it sent)."""
        for sid in list(self._streams):
            self.close(sid)


class _Stream:
    """One ``rr.RecordingStream`` and its file, and the roots recorded into it."""

    def __init__(self, sid: int, path: Path, recording_id: str):
        self.sid, self.path, self.recording_id = sid, path, recording_id
        self.stream: rr.RecordingStream | None = None
        self.sink: FileSink | None = None
        self.roots: dict[str, _Root] = {}
        self.failure: str | None = None  # the writer's own failure (a traceback), reported once
        self.error: OSError | None = None  # the file could not be opened
        self.reported = False  # a write error was reported

    def open(self, name: str | None, blueprint: tuple | None) -> None:
        bp = None if blueprint is None else build_blueprint(*blueprint[:3], trail_map=blueprint[3])
        self.stream = new_stream(self.recording_id)
        self.sink = FileSink(self.path)
        self.sink.attach(self.stream, default_blueprint=bp)
        if name:
            self.stream.send_recording_name(name)

    def begin(self, root: str, scene: dict[str, Any], meta: dict[str, Any]) -> None:
        r = self.roots[root] = _Root(self.stream, root, meta)
        r.begin(scene, meta)

    def run(self, report: Report, fn: Callable, *args: Any) -> None:
        """Do ``fn(*args)`` unless this stream has failed; report a write error or a failure once."""
        if self.failure is not None or self.sink_error() is not None:
            return
        try:
            fn(*args)
            if self.stream is not None:  # what this message logged row by row becomes its own chunks now: the
                self.stream.flush(timeout_sec=0.0)  # chunking follows the messages, not the batcher's timing
        except OSError as exc:  # the file could not even be opened (a full or read-only device)
            if self.sink is None:
                self.error = exc
            else:
                self.failure = traceback.format_exc()
                report("failed", self.sid, self.failure)
                return
        except Exception:  # the writer's own failure: the recording cannot be trusted
            self.failure = traceback.format_exc()
            report("failed", self.sid, self.failure)
            return
        err = self.sink_error()
        if err is not None and not self.reported:
            self.reported = True
            report("error", self.sid, (err.errno, err.strerror))

    def sink_error(self) -> OSError | None:
        return self.error if self.sink is None or self.sink.error is None else self.sink.error

    def close(self, remove: bool) -> Any:
        """Disconnect and finish the file; what went wrong, if anything (see the module's doc)."""
        remove = remove or self.failure is not None
        if self.stream is not None and not remove:
            try:
                for r in self.roots.values():
                    r.send()
            except Exception:  # the writer's own failure: no file claims to be good
                self.failure, remove = traceback.format_exc(), True
        if self.stream is not None:
            with contextlib.suppress(Exception):
                self.stream.disconnect()
        if self.sink is None:  # the file was never opened for writing: the recorder's empty file goes
            with contextlib.suppress(OSError):
                self.path.unlink()
            if self.error is not None:
                return ("error", (self.error.errno, self.error.strerror or str(self.error)))
        else:
            try:
                self.sink.finish(remove=remove)
            except RecordingWriteError as exc:
                return ("error", (exc.cause.errno, exc.cause.strerror or str(exc.cause)))
        return ("failed", self.failure) if self.failure else None


class _Root:
    """What one entity root of a stream logs: its properties and static world at ``begin``, then its batches.

    ``meta``: ``root``, ``member`` (a robot of a ``[[robots]]`` world), ``robot`` (its index), ``statics`` (log
    the world: not for a fleet's own root, whose robots do), ``color``, ``cell``, ``view`` and ``toml`` (the
    world's free-space box and TOML text), ``run`` and ``params`` (the properties, or ``None``).
    """

    def __init__(self, stream: rr.RecordingStream, root: str, meta: dict[str, Any]):
        self.s, self.root = stream, root
        self.member = bool(meta.get("member"))
        self.surface = not FLEET_ROOT.fullmatch(root)  # a fleet's robots have no 3D surface (their maps differ)
        self.lw = 0.02
        self.templates: encode.FrameTemplates | None = None
        self.surfaces = encode.Surfaces()
        self.held = encode.Held(root)  # what the hand-overs of the steps waiting brought
        self.waiting = 0  # steps waiting

    def _p(self, key: str) -> str:
        return entity_path(key, self.root)

    def _prop(self, name: str) -> str:
        return f"{self.root}.{name}" if self.root else name

    def begin(self, scene: dict[str, Any], meta: dict[str, Any]) -> None:
        if meta.get("run") is not None:
            self.s.send_property(self._prop("run"), properties(meta["run"]))
        if meta.get("params"):
            self.s.send_property(self._prop("params"), properties(meta["params"]))
        if meta.get("statics", True):
            self._log_static(scene, meta)

    def _log_static(self, scene: dict[str, Any], meta: dict[str, Any]) -> None:
        s, p = self.s, self._p
        xmin, ymin, xmax, ymax = scene["bounds"]
        vx0, vy0, vx1, vy1 = meta["view"]
        span = max(vx1 - vx0, vy1 - vy0)  # what the view frames sets the line widths
        lw = self.lw = span / 1000.0  # line radius: 0.02 m (0.04 m wide) in a 20 m world
        robot = int(meta.get("robot", 0))
        color = tuple(meta["color"])
        scene_owner = not self.member or robot == 0  # who logs the world itself
        if self.member:  # y-up once per robot subtree, and once for the scene's world
            base = FLEET_ROOT.fullmatch(self.root).group(1) or ""
            tops = ["/" + self.root] + ([join_path(base, "world")] if scene_owner else [])
        else:
            tops = [join_path(self.root, t) for t in FLIPPED]
        for top in tops:
            s.log(top, _Y_UP, static=True)
        # the batcher orders one flush's chunks of an entity by a hash (another order in another process): the
        # flips go alone, so that no entity has two chunks in one flush and the file is the same from any process
        s.flush(timeout_sec=0.0)
        if scene_owner:
            s.log(p("bounds"), rr.LineStrips2D([[[xmin, ymin], [xmax, ymin], [xmax, ymax], [xmin, ymax], [xmin, ymin]]],
                                                radii=lw, colors=[C_BOUNDS], draw_order=10), static=True)
            polys = [np.vstack([ring, ring[:1]]) for ring in scene["rings"]]
            s.log(p("obstacles"), [col.polylines2d(rr.LineStrips2D.descriptor_strips(), polys)],
                  rr.LineStrips2D.from_fields(radii=lw, colors=[C_OBSTACLE], draw_order=10), static=True)
            for m, ring in enumerate(scene["movers"]):  # the outline about its reference point, moved every step
                s.log(f"{p('movers')}/{m}", rr.LineStrips2D([np.vstack([ring, ring[:1]])], radii=1.5 * lw,
                                                            colors=[C_MOVER], draw_order=12), static=True)
        start, r, goal, tol = scene["agents"][robot]
        label = f"{robot}: " if self.member else ""
        s.log(p("start"), rr.Points2D([start], radii=0.5 * r, colors=[C_START], labels=[f"{label}start"],
                                      draw_order=11), static=True)
        s.log(p("goal"), rr.Points2D([goal], radii=0.5 * r, colors=[C_GOAL], labels=[f"{label}goal"], draw_order=11),
              rr.Ellipses2D(centers=[goal], half_sizes=[[tol, tol]], line_radii=lw, colors=[C_GOAL], draw_order=11),
              static=True)
        s.log(p("robot"), styled(rr.Points2D, radii=r, colors=(color,), draw_order=30), static=True)
        s.log(p("path"), styled(rr.LineStrips2D, radii=lw, colors=(color[:3] + (200,),), draw_order=20), static=True)
        s.log(p("scan"), styled(rr.LineStrips2D, radii=lw / 4, colors=(C_RAY,), draw_order=15), static=True)
        s.log(p("hits"), styled(rr.Points2D, radii=1.5 * lw, colors=(C_HIT,), draw_order=16), static=True)
        cell = meta["cell"]
        # known cells: at least 1.5 line widths, so that walls read on a big map too
        s.log(p("occupancy"), styled(rr.Points2D, radii=max(0.5 * cell, 1.5 * lw), colors=(C_OCCUPIED,),
                                     draw_order=-10), static=True)
        for key in FORCES:
            s.log(p(key), styled(rr.Arrows2D, radii=lw, colors=(C_FORCE[key],), draw_order=40), static=True)
        label = f"{self.root}: " if self.root else ""
        for name in METRICS:
            colour = color if self.root else C_METRIC[name]  # shared files: one colour per run
            s.log(p(name), styled(rr.SeriesLines, names=label + METRIC_LABELS[name], colors=(colour,), widths=1.5),
                  static=True)
        s.log(p("gradient"), styled(rr.Arrows2D, radii=0.75 * lw, colors=(C_GRADIENT,), draw_order=5), static=True)
        if not self.member:
            s.log(p("surface"), rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
            s.log(p("surface_robot"), styled(rr.Points3D, radii=r, colors=(color,)), static=True)

    # -- batches ----------------------------------------------------------------------------------
    def batch(self, b: Batch) -> None:
        """Take a hand-over: its images and steps are worked out now into what their columns need (see
        :class:`~ebapf_sim.recording.encode.StepColumns`), and wait, with those before, until :data:`CHUNK_STEPS`
        steps are waiting; then :meth:`send` wraps them and sends one chunk per entity. The controller drawings
        are logged now. The images come first: they give the rows their surfaces."""
        held, surfaces = self.held, self.surfaces
        for frames in b.frames:
            held.frames.append(encode.frame_values(frames, self._templates(frames), surfaces, self.surface))
        for step, time_s, kind, name, value in b.viz:
            self._log_viz(step, time_s, kind, name, value)
        if b.steps is not None:
            held.steps.add(b.steps, surfaces)
            surfaces.next_batch()
            self.waiting += b.steps.rows.shape[0]
        held.add_rows(b)
        if self.waiting >= CHUNK_STEPS:
            self.send()

    def send(self) -> None:
        """Send what waits, one ``send_columns`` chunk per entity (two for the sources: their rows and their
        clears; one per run of images of one shape)."""
        held, self.held, self.waiting = self.held, encode.Held(self.root), 0
        skip = "" if self.surface else entity_path("surface_robot", self.root)  # a fleet's robots: no surface
        pending: dict[tuple[str, str], list[tuple[list, list]]] = {}  # (entity, kind) -> its columns, in order

        def keep(batches: Any, kind: str = "") -> None:
            for entity, indexes, columns in batches:
                if entity != skip:
                    pending.setdefault((entity, kind), []).append((indexes, columns))

        for run in held.frame_runs():
            keep(encode.frame_batches(run, self.root))
        keep(held.steps.batches())
        events = [(step, t, {"text": text, "level": _EVENT_LEVELS.get(kind, rr.TextLogLevel.INFO), "kind": kind})
                  for step, t, text, kind in held.events]
        keep(encode.row_batch(self._p("events"), _T_EVENT, events, extra="kind"))
        keep(encode.row_batch(self._p("sources"), _T_SOURCES, [(step, t, {"positions": f["positions"],
                                                                          "labels": f["labels"]})
                                                              for step, t, f in held.sources]))
        keep(encode.row_batch(self._p("source_radius"), _T_SOURCE_RADII,
                              [(step, t, {"centers": f["centers"], "half_sizes": f["half_sizes"]})
                               for step, t, f in held.sources]))
        keep(encode.row_batch(self._p("sources"), _T_CLEAR, [(step, t, {}) for step, t in held.source_clears]),
             kind="clear")
        if held.movers:
            keep(self._mover_batches(held.movers))
        for (entity, _), pieces in pending.items():
            indexes, columns = pieces[0] if len(pieces) == 1 else encode.joined(pieces)
            self.s.send_columns(entity, indexes, columns)

    def _templates(self, frames: Any) -> encode.FrameTemplates:
        """The templates of ``frames``' shape (static transforms logged when the shape is new)."""
        t = self.templates
        if t is not None and t.geometry.key == frames.key and t.u_max == frames.u_max:
            return t
        shape, x0, y0, cell = frames.key
        g = FieldGeometry(shape, x0, y0, cell, frames.u_max)
        if t is None or t.geometry.key != frames.key:
            self.s.log(self._p("potential"), rr.Transform3D(translation=[x0, y0, 0.0], scale=[cell, cell, 1.0]),
                       static=True)
            if self.surface:
                self.s.log(self._p("surface"), rr.Mesh3D.from_fields(triangle_indices=g.triangles), static=True)
        self.templates = t = encode.FrameTemplates(g, frames.u_max)
        return t

    def _mover_batches(self, rows: list[tuple]) -> list[encode.Batch]:
        steps = np.array([r[0] for r in rows], np.int64)
        times = np.array([r[1] for r in rows], np.float64)
        pos = np.stack([r[2] for r in rows])  # (T, M, 2)
        out = []
        for m in range(pos.shape[1]):
            xyz = np.column_stack([pos[:, m, :], np.zeros(len(rows))])
            out.append((f"{self._p('movers')}/{m}", col.time_columns(steps, times),
                        list(rr.Transform3D.columns(translation=xyz))))
        return out

    def _log_viz(self, step: int, time_s: float, kind: str, name: str, value: Any) -> None:
        """A controller's drawing (``ControlTrace.viz``) under ``/controller/NAME``: circles as ``Ellipses2D``,
        points as ``Points2D`` (labelled with the name), text as a ``TextDocument``; an empty value clears it."""
        s = self.s
        s.set_time("step", sequence=step)
        s.set_time("sim_time", duration=time_s)
        path = join_path(self.root, f"controller/{name}")
        if not value:
            s.log(path, rr.Clear(recursive=False))
        elif kind == "circles":
            arr = np.asarray(value, float).reshape(-1, 3)
            s.log(path, rr.Ellipses2D(centers=arr[:, :2], half_sizes=np.repeat(arr[:, 2:3], 2, 1), line_radii=self.lw,
                                      colors=[C_CONTROLLER], draw_order=33))
        elif kind == "points":
            s.log(path, rr.Points2D(np.asarray(value, float).reshape(-1, 2), radii=5.0 * self.lw,
                                    colors=[C_CONTROLLER], labels=[name], draw_order=34))
        else:
            s.log(path, rr.TextDocument(str(value)))

