"""The recorders: :class:`RerunRecorder` (one episode) and :class:`SharedRecording` (several in one file), and
the ``--record`` path check.

A recorder keeps what the episode gives it (:mod:`ebapf_sim.recording.buffer`) and hands it over in batches
to the writer (:mod:`ebapf_sim.recording.writer`) through this process's channel
(:mod:`ebapf_sim.recording.channel`): by default a writer process, so this module does not import rerun.
"""

from __future__ import annotations

import contextlib
import functools
import math
import os
import re
import threading
from collections import OrderedDict
from collections.abc import Sequence
from itertools import count
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

import ebapf_sim
from ebapf_sim.fileio import UnwritablePathError, check_writable
from ebapf_sim.recording.buffer import BATCH_STEPS, FRAMES_MAX, Batch, FrameBuffer, StepBuffer, plain, scene_of
from ebapf_sim.recording.channel import channel
from ebapf_sim.recording.sink import RecordingWriteError
from ebapf_sim.recording.style import (
    C_ROBOT,
    FLEET_ROOT,
    FORCE_M_PER_N,
    FORCE_MAX_M,
    ROOT_COLOURS,
    U_MAX_J,
    FieldGeometry,
    join_path,
)
from ebapf_sim.types import Event, FieldImage, StepRecord, VirtualSource, Viz

_TERMINAL_KINDS = ("goal_reached", "timeout")
_WORLDS: OrderedDict[int, tuple[Any, tuple[float, ...], str, int, dict[str, Any]]] = OrderedDict()
_WORLDS_KEPT = 4
_WORLDS_LOCK = threading.Lock()  # recorders may begin in several threads at once
_SCENE_KEYS = count(1)
SNAPSHOT_EVERY = 5
"""A forgetting map's ``/map/occupancy`` snapshot is logged at most every this many steps (when it changed)."""
_NO_CELLS = np.zeros((0, 2))
_ROOT_RE = re.compile(r"(?!\.\.?(/|$))[A-Za-z0-9_.-]+(/(?!\.\.?(/|$))[A-Za-z0-9_.-]+)*")  # no "." or ".." part
_writing: dict[Path, tuple[int, int]] = {}  # the files this process's streams write: (channel, stream) of each
_writing_lock = threading.Lock()


class StreamRef(NamedTuple):
    """A stream opened in the writer: the channel to it, its id, and its file."""

    channel: Any
    sid: int
    path: Path


class RecordingPathError(UnwritablePathError):
    """A ``--record`` path that cannot be written (the message is one line naming the path)."""


RRD_MAGIC = b"RRF2"
"""The first bytes of every ``.rrd`` file rerun-sdk 0.41 writes."""


def check_record_path(path: str | os.PathLike) -> Path:
    """Validate a recording path before an episode starts.

    Args:
        path: the ``.rrd`` file to write (it may exist; it is overwritten; ``~`` is expanded).

    Returns:
        The path as a :class:`~pathlib.Path`.

    Raises:
        RecordingPathError: the path cannot be written (see :func:`~ebapf_sim.fileio.check_writable`),
            does not end in ``.rrd``, or names a file that is not a recording (a recording, or an empty
            file, is overwritten; anything else is the user's and stays).
    """
    try:
        p = check_writable(Path(path).expanduser())
    except UnwritablePathError as exc:
        raise RecordingPathError(str(exc)) from None
    if p.suffix != ".rrd":
        raise RecordingPathError(f"{p}: a recording path must end in .rrd")
    head = b""
    # (a file that cannot be read was judged writable: it is overwritten)
    with contextlib.suppress(OSError), p.open("rb") as f:
        head = f.read(len(RRD_MAGIC))
    if head and head != RRD_MAGIC:
        raise RecordingPathError(f"{p}: exists and is not a Rerun recording; not overwritten (remove it or "
                                 f"record to another path)")
    return p


def default_record_path(world_name: str, controller: str, seed: int) -> Path:
    """``{world}_{controller}_seed{seed}.rrd`` in the current directory (unsafe characters -> ``_``)."""
    return Path(f"{_slug(world_name)}_{_slug(controller)}_seed{seed}.rrd")


def default_recording_id(world_name: str, controller: str, seed: int) -> str:
    """The recording id used when none is given: the same episode always gets the same id."""
    return f"{_slug(world_name)}_{_slug(controller)}_seed{seed}"


class RerunRecorder:
    """Records one episode to a Rerun ``.rrd`` file (implements the ``Recorder`` protocol).

    Per-step data is buffered into preallocated numpy arrays and handed to the writer every
    ``batch_steps`` steps and at the end, so memory stays flat on long runs; images are recorded only
    when they change, throttled by ``field_every``. Images, events, source changes and controller drawings
    wait for the same batches (at most :data:`~ebapf_sim.recording.buffer.FRAMES_MAX` images): nothing is
    logged row by row while the episode runs (see :mod:`ebapf_sim.recording.buffer`). The writer (a writer
    process by default, see :mod:`ebapf_sim.recording.channel`) is started when the recorder is made.

    Example:
        >>> with RerunRecorder("run.rrd") as rec:                      # doctest: +SKIP
        ...     run_episode(world, "ebapf", seed=0, recorder=rec)

    Args:
        path: the ``.rrd`` file (checked with :func:`check_record_path`; the file is created at
            :meth:`begin`). Ignored when ``stream`` is given.
        recording_id: defaults to :func:`default_recording_id` of the episode.
        field_every: fewest steps between two field images caused by grid changes.
        entity_root: prefix of every entity path (``""``: paths start at ``/``).
        stream: log into this stream of another recorder (see :class:`SharedRecording`); :meth:`end` then
            hands its last batch over but does not close the stream, and no blueprint or file is set up.
        blueprint: embed the default blueprint in the file.
        u_max: top of the potential's colour and height range (J); ``None`` (the default): 1.1 times
            the potential at the robot in the first field image (at least 1 J), so the start is just below
            the top of the range on any world (30 J at the paper worlds' scale, more on a big map).
        batch_steps: steps buffered between two batches.
        color: RGBA of the robot and its path (default orange).
    """

    def __init__(self, path: str | os.PathLike | None, *, recording_id: str | None = None, field_every: int = 100,
                 entity_root: str = "", stream: StreamRef | None = None, blueprint: bool = True,
                 u_max: float | None = None, batch_steps: int = BATCH_STEPS,
                 color: tuple[int, int, int, int] = C_ROBOT):
        if isinstance(field_every, bool) or not isinstance(field_every, int) or field_every < 1:
            raise ValueError(f"field_every: must be an integer >= 1 (got {field_every!r})")
        if not isinstance(entity_root, str):
            raise ValueError(f"entity_root: must be a string (got {entity_root!r})")
        if u_max is not None and not (math.isfinite(u_max) and u_max > 0):
            raise ValueError("u_max: must be a finite number > 0")
        if batch_steps < 1:
            raise ValueError("batch_steps: must be >= 1")
        self.path = None if stream is not None or path is None else check_record_path(path)
        if self.path is None and stream is None:
            raise ValueError("a path or a stream is required")
        self.recording_id = recording_id
        self.field_every = int(field_every)
        self.root = entity_root.strip("/")
        if self.root and not _ROOT_RE.fullmatch(self.root):
            raise ValueError(f"entity_root {entity_root!r}: use letters, digits, '_', '-', '.' (and '/'; no part "
                             f"'.' or '..')")
        self._u_max_given = None if u_max is None else float(u_max)
        self.batch_steps = int(batch_steps)
        self.color = color
        self._blueprint = blueprint
        self._stream = stream
        self._owns_stream = stream is None
        self._channel = channel() if stream is None else stream.channel  # a writer process starts now
        self._begun = False
        self._closed = False
        self._failed = False
        self._reset_state()

    def _reset_state(self) -> None:
        self._buf: StepBuffer | None = None
        self._last_field_step = -(10**9)
        self._grid_dirty = False
        self._occ_n = 0  # occupied cells of the grid already buffered
        self.u_max = U_MAX_J if self._u_max_given is None else self._u_max_given
        self._grid = None
        self._frames: FrameBuffer | None = None  # the field images not handed over yet (None before the first)
        self._batch = Batch()  # the occasional rows of the next batch
        self._last_step = -1
        self._last_time = 0.0
        self._dt = None
        self._goal = (0.0, 0.0)
        self._bounds: tuple[float, ...] | None = None
        self._view: tuple[float, ...] | None = None
        self._viz_last: dict[tuple[str, str], Any] = {}
        self._robot = 0  # which robot of the world this recorder draws
        self._members: list[RerunRecorder] = []  # a [[robots]] world: one recorder per robot, into this stream
        self._logs_movers = False
        self._forget = False  # the map forgets: /map/occupancy holds snapshots of the known cells
        self._snap_step = -(10**9)
        self._snap_version = -1

    # -- context manager ------------------------------------------------------------------------
    def __enter__(self) -> RerunRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def stream(self) -> StreamRef | None:
        """The writer's stream this recorder logs into (opened at :meth:`begin` unless one was given)."""
        return self._stream

    @property
    def begun(self) -> bool:
        """Whether :meth:`begin` has opened the recording (its file exists from then on, until a write error)."""
        return self._begun and not self._failed

    @property
    def bounds(self) -> tuple[float, ...] | None:
        """The recorded world's bounds (known after :meth:`begin`)."""
        return self._bounds

    @property
    def view_bounds(self) -> tuple[float, ...] | None:
        """What the blueprint's world view frames: the free space's bounding box (known after :meth:`begin`)."""
        return self._view

    # -- Recorder protocol ----------------------------------------------------------------------
    def wants_field(self, step: int, grid_changed: bool, sources_changed: bool) -> bool:
        """Whether the episode should compute a :class:`FieldImage` for this step.

        True at step 0, when the sources changed, and when the known grid changed since the last
        field and at least ``field_every`` steps have passed since it.
        """
        self._grid_dirty = self._grid_dirty or grid_changed
        if step == 0 or sources_changed:
            return True
        return self._grid_dirty and step - self._last_field_step >= self.field_every

    def begin(self, world: Any, meta: dict[str, Any]) -> None:
        """Open the stream (and file), store the run's properties and log the static world."""
        if self._closed:
            raise RuntimeError("this recorder is closed; use a new one per episode")
        self._reset_state()
        controller = str(meta.get("controller", "?"))
        seed = meta.get("seed", 0)
        params = dict(meta.get("params", {}))
        self._dt = params.get("dt_s")
        self._cell = params.get("cell_m")
        if self.recording_id is None:
            self.recording_id = default_recording_id(world.name, controller, seed)
        self._view, toml, key, scene = _world_facts(world)  # the view frames the free space (a ROS map's
        self._forget = bool(meta.get("forget", False))       # unknown border is not)
        member = bool(FLEET_ROOT.fullmatch(self.root))
        fleet = ([join_path(self.root, f"robots/{k}").lstrip("/") for k in range(len(world.agents))]
                 if world.multi_robot and not member else [])
        ch = self._channel
        if self._owns_stream:
            self._stream = _open_stream(ch, self.path, self.recording_id,
                                        f"{world.name} / {controller} / seed {seed}",
                                        (fleet or [self.root], tuple(world.bounds), self._view, not self._forget)
                                        if self._blueprint else None)
        self._begun = True
        sid = self._stream.sid
        self._bounds = tuple(world.bounds)
        run = None if member else plain(
            {"world": world.name, "world_source": str(world.source), "controller": controller, "seed": seed,
             "version": ebapf_sim.__version__, "rerun_version": _rerun_version(), "recording_id": self.recording_id,
             "entity_root": self.root, "field_every": self.field_every, "u_max": self._u_max_given or 0.0,
             "force_m_per_n": FORCE_M_PER_N, "force_max_m": FORCE_MAX_M, "world_toml": toml})
        cell = float(self._cell) if isinstance(self._cell, int | float) and self._cell > 0 else 0.1
        info = {"run": run, "params": plain(params), "member": member, "robot": int(meta.get("robot", 0)),
                "color": self.color, "cell": cell, "view": self._view, "statics": not fleet}
        ch.begin(sid, self.root, key, scene, info)
        if fleet:  # the scene: each robot's recorder logs below /robots/K, robot 0's also the scene's world
            robots = meta.get("robots") or [{} for _ in fleet]
            for k, root in enumerate(fleet):
                rec = RerunRecorder(None, recording_id=self.recording_id, field_every=self.field_every,
                                    entity_root=root, stream=self._stream, blueprint=False,
                                    u_max=self._u_max_given, batch_steps=self.batch_steps,
                                    color=ROOT_COLOURS[k % len(ROOT_COLOURS)])
                rec.begin(world, {"controller": robots[k].get("controller", controller), "seed": seed,
                                  "params": robots[k].get("params", params), "forget": self._forget, "robot": k})
                self._members.append(rec)
            return
        self._robot = int(meta.get("robot", 0))
        self._logs_movers = bool(world.movers) and self._robot == 0
        goal = world.agents[self._robot].goal.position
        self._goal = (float(goal[0]), float(goal[1]))
        self._buf = StepBuffer(self.batch_steps, int(world.sensor.rays))

    def robot(self, k: int) -> RerunRecorder:
        """Robot ``k``'s recorder in a ``[[robots]]`` world (after :meth:`begin`); this one otherwise."""
        if not self._members:
            if k != 0:
                raise IndexError(f"robot {k}: this recording has one robot")
            return self
        return self._members[k]

    def log_step(self, rec: StepRecord) -> None:
        """Buffer one step, and its image, events and source changes if it has any (all handed over per batch)."""
        buf = self._buf
        if buf is None or self._closed:  # a fleet's own recorder has no buffer: its robots' recorders do
            raise RuntimeError("log_step before begin() or after close()" if not self._members
                               else "a [[robots]] world's steps go to recorder.robot(k)")
        if buf.n >= buf.cap:  # a full batch leaves when the next step comes: the last one leaves with the final pose
            self._flush()
        if self._logs_movers and rec.movers is not None:
            self._batch.movers.append((rec.step, rec.time_s, rec.movers.copy()))
        self._last_step, self._last_time = rec.step, rec.time_s
        self._grid = grid = rec.grid
        if rec.field is not None:
            if self._frames is None and self._u_max_given is None:
                self._set_u_max(rec.field, rec.position)
            self._log_field(rec.step, rec.time_s, rec.field)
        trace = rec.trace
        if trace.sources_changed:
            self._log_sources(rec.step, rec.time_s, trace.sources)
        if trace.events:
            for event in trace.events:
                self._log_event(event, rec.time_s)
        if trace.viz is not None:
            self._log_viz(rec.step, rec.time_s, trace.viz)
        if self._forget or grid.n_occupied != self._occ_n:  # (the common case, no new cell, without a call)
            buf.append(rec, self._known_cells(grid, rec.step))
        else:
            buf.append(rec, _NO_CELLS)

    def end(self, result: dict[str, Any], final_events: Sequence[Event] = ()) -> None:
        """Log the final events and state, store the result, and close (own stream only).

        Args:
            result: the episode's result (``EpisodeResult.as_dict()``); ``wall_time_s`` is not stored.
            final_events: the events no :meth:`log_step` carried: those of the final pose (goal
                reached, timeout), at step ``result["steps"]``. Events of steps already logged are
                skipped, so the episode's whole event list gives the same file. An interrupted
                episode (``outcome == "interrupted"``) without a final event gets an
                ``interrupted`` event at the last known pose.
        """
        if not self._begun or self._closed:
            return
        if self._failed:  # a write failed: nothing more to log; close() removes the file and says why
            self.close()
            return
        try:
            for k, member in enumerate(self._members):  # a fleet: each robot's final state, then the scene's
                mine = [e for e in final_events if dict(e.data).get("robot") == k]
                try:
                    member._log_final(result["robots"][k], mine)
                finally:
                    member.close()
            if not self._members:
                self._log_final(result, final_events)
            self._flush()
            # without wall_time_s: the same episode gives the same recording (``rerun rrd compare`` passes)
            deterministic = {k: v for k, v in result.items() if k != "wall_time_s"}
            if "robots" in deterministic:  # a fleet: each robot's result without its wall time too
                deterministic["robots"] = [{k: v for k, v in r.items() if k != "wall_time_s"}
                                           for r in deterministic["robots"]]
            self._channel.send("prop", self._stream.sid, self._prop("result"), plain(deterministic))
        finally:
            self.close()

    def close(self) -> None:
        """Hand over what is buffered and finish the file (idempotent; waits until it is written).

        A recorder writing into a shared stream only hands its buffer over. Raises
        :class:`~ebapf_sim.recording.sink.RecordingWriteError` when the file could not be written
        completely; the file is then removed.
        """
        if self._closed:
            return
        self._closed = True
        if not self._begun:
            return
        try:
            if not self._failed:
                self._flush()
        finally:
            if self._owns_stream and self._stream is not None:
                _close_stream(self._stream)

    # -- occasional content ---------------------------------------------------------------------
    def _prop(self, name: str) -> str:
        return f"{self.root}.{name}" if self.root else name

    def _set_u_max(self, f: FieldImage, pos: np.ndarray) -> None:
        """The automatic colour range: 1.1 x the potential at the robot in the first image (>= 1 J)."""
        h, w = f.u.shape
        ix = min(max(int((float(pos[0]) - f.x0) / f.cell_m), 0), w - 1)
        iy = min(max(int((float(pos[1]) - f.y0) / f.cell_m), 0), h - 1)
        u = float(f.u[iy, ix])
        self.u_max = max(1.0, 1.1 * u) if math.isfinite(u) else U_MAX_J
        self._channel.send("prop", self._stream.sid, self._prop("field"), {"u_max_j": self.u_max})

    def _log_field(self, step: int, time_s: float, f: FieldImage) -> None:
        """Keep the image for the next batch (handed over earlier when :data:`FRAMES_MAX` are waiting, or when
        the images change shape: a new grid)."""
        self._last_field_step = step
        self._grid_dirty = False
        frames = self._frames
        key = (tuple(f.u.shape), f.x0, f.y0, f.cell_m)
        if frames is None or frames.geometry.key != key:
            if frames is not None and len(frames):
                self._hand_over(Batch(frames=[frames.take()]))
            self._frames = frames = FrameBuffer(FieldGeometry(key[0], f.x0, f.y0, f.cell_m, self.u_max), self.u_max)
        frames.add(step, time_s, self._buf.n, f)
        if len(frames) >= FRAMES_MAX:
            self._hand_over(Batch(frames=[frames.take()]))

    def _known_cells(self, grid: Any, step: int, *, final: bool = False) -> np.ndarray:
        """What ``/map/occupancy`` gets at ``step``: the cells that became known (a hits-only map), or for
        a forgetting map a snapshot of every known cell, at most every :data:`SNAPSHOT_EVERY` steps (and at
        the ``final`` pose) and only when the map changed. A view of the grid's own array: the step buffer
        copies it at once."""
        if not self._forget:
            n = grid.n_occupied
            if n == self._occ_n:
                return _NO_CELLS
            cells = grid.occupied_centers[self._occ_n:n]
            self._occ_n = n
            return cells
        if grid.version == self._snap_version or (not final and step - self._snap_step < SNAPSHOT_EVERY):
            return _NO_CELLS
        self._snap_step, self._snap_version = step, grid.version
        return grid.occupied_centers

    def _log_sources(self, step: int, time_s: float, sources: tuple[VirtualSource, ...]) -> None:
        """The active sources (and their spawn circles), or a recursive clear when none is left."""
        if not sources:
            self._batch.source_clears.append((step, time_s))
            return
        self._batch.sources.append((step, time_s, {
            "positions": [tuple(src.position) for src in sources], "labels": [f"source {src.ident}" for src in sources],
            "centers": [tuple(src.spawn_point) for src in sources],
            "half_sizes": [(src.radius_m, src.radius_m) for src in sources]}))

    def _log_viz(self, step: int, time_s: float, viz: Viz) -> None:
        """A controller's own drawings (``ControlTrace.viz``), under ``/controller/NAME``: each entity only
        when its value changes (see :meth:`ebapf_sim.recording.writer._Root._log_viz`)."""
        for kind, entries in (("circles", viz.circles), ("points", viz.points), ("text", viz.text)):
            for name, value in entries:
                key = (kind, name)
                if self._viz_last.get(key) == value:
                    continue
                self._viz_last[key] = value
                self._batch.viz.append((step, time_s, kind, name, value))

    def _log_event(self, event: Event, time_s: float) -> None:
        x, y = event.position
        text = f"{event.kind} at ({x:.2f}, {y:.2f})" + (f": {event.detail}" if event.detail else "")
        self._batch.events.append((event.step, time_s, text, event.kind))

    def _log_final(self, result: dict[str, Any], final_events: Sequence[Event]) -> None:
        """The final events (and an interruption) and the final pose; see :meth:`end`."""
        fresh = [e for e in final_events if e.step > self._last_step]
        n = int(result.get("steps", self._last_step + 1))
        if result.get("outcome") == "interrupted" and not any(e.kind in _TERMINAL_KINDS for e in fresh):
            pos = self._buf.last_position() if self._buf is not None else (math.nan, math.nan)
            fresh.append(Event("interrupted", n, pos, f"interrupted after {n} steps"))
        for e in fresh:
            self._log_event(e, self._time_of(e.step))
        final = next((e for e in fresh if e.kind in _TERMINAL_KINDS and e.step == self._last_step + 1), None)
        if final is not None:
            self._buf.append_pose(final.step, self._time_of(final.step), np.asarray(final.position, float),
                                  math.dist(final.position, self._goal),
                                  None if self._grid is None
                                  else self._known_cells(self._grid, final.step, final=True))

    def _time_of(self, step: int) -> float:
        if self._dt is not None:
            return step * float(self._dt)
        return self._last_time / self._last_step * step if self._last_step > 0 else 0.0

    # -- batches ----------------------------------------------------------------------------------
    def _flush(self) -> None:
        """Hand over everything waiting: the images, the steps, the events, the sources, the drawings, the
        movers. Taken from the buffers before it is sent, so that an interrupt during the hand-over cannot
        make close() send the same rows again."""
        batch, self._batch = self._batch, Batch()
        if self._frames is not None and len(self._frames):
            batch.frames.append(self._frames.take())
        if self._buf is not None:
            batch.steps = self._buf.take()
        if batch:
            self._hand_over(batch)
        self._check()

    def _hand_over(self, batch: Batch) -> None:
        self._channel.send("batch", self._stream.sid, self.root, batch)

    def _check(self) -> None:
        """Raise what the writer reported of this recording so far (a write error: the file is removed at close)."""
        err = self._channel.error(self._stream.sid)
        if err is not None:
            self._failed = True
            _raise(self._stream.path, err, removed=False)


class SharedRecording:
    """One ``.rrd`` holding several episodes, each under its own entity root (``ebapf compare``).

    Example:
        >>> with SharedRecording("cmp.rrd", "cmp-seed0") as shared:      # doctest: +SKIP
        ...     for c in ("apf", "ebapf"):
        ...         run_episode(world, c, seed=0, recorder=shared.recorder(c))

    The blueprint (all roots' worlds overlaid in one 2D view, a 3D surface tab per root, all
    metrics in one plot, all events in one log) is sent when the recording is closed.

    Args:
        path: the ``.rrd`` file.
        recording_id: the id of the one recording.
        field_every: passed to every recorder.
        blueprint: send the blueprint at :meth:`close`.
    """

    def __init__(self, path: str | os.PathLike, recording_id: str, *, field_every: int = 100, blueprint: bool = True):
        self.path = check_record_path(path)
        self.recording_id = recording_id
        self.field_every = field_every
        self._blueprint = blueprint
        self._stream = _open_stream(channel(), self.path, recording_id, None, None)
        self._recorders: list[RerunRecorder] = []
        self._closed = False

    @property
    def stream(self) -> StreamRef:
        return self._stream

    def recorder(self, entity_root: str, **kwargs: Any) -> RerunRecorder:
        """A recorder writing below ``/{entity_root}`` into this recording (open: before :meth:`close`)."""
        if self._closed:
            raise RuntimeError(f"{self.path}: this shared recording is closed; open a new one")
        root = entity_root.strip("/") if isinstance(entity_root, str) else entity_root
        if not root or any(r.root == root for r in self._recorders):
            raise ValueError(f"entity_root {entity_root!r}: must be non-empty and unique in the recording")
        kwargs.setdefault("field_every", self.field_every)
        kwargs.setdefault("color", ROOT_COLOURS[len(self._recorders) % len(ROOT_COLOURS)])
        rec = RerunRecorder(self.path, recording_id=self.recording_id, entity_root=root, stream=self._stream,
                            blueprint=False, **kwargs)
        self._recorders.append(rec)
        return rec

    def close(self) -> None:
        """Flush every recorder, send the blueprint, and finish the file (idempotent; waits until it is written)."""
        if self._closed:
            return
        self._closed = True
        try:
            for rec in self._recorders:
                rec.close()
            first = next((r for r in self._recorders if r.bounds is not None), None)
            if self._blueprint and first is not None:
                self._stream.channel.send("blueprint", self._stream.sid,
                                          ([r.root for r in self._recorders], first.bounds, first.view_bounds, True))
        finally:
            _close_stream(self._stream)

    def __enter__(self) -> SharedRecording:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _open_stream(ch: Any, path: Path, recording_id: str, name: str | None, blueprint: tuple | None) -> StreamRef:
    """Create the file (a :class:`RecordingWriteError` now when it cannot even be created) and open its stream;
    a file another stream of this process is writing is refused (:class:`RecordingPathError`), untouched."""
    key = path.resolve()
    sid = ch.new_stream()
    with _writing_lock:
        if key in _writing:
            raise RecordingPathError(f"{path}: another recording of this process is writing this file; give each "
                                     f"recording its own path")
        _writing[key] = (id(ch), sid)
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | getattr(os, "O_CLOEXEC", 0), 0o644)
        os.close(fd)
    except OSError as exc:
        _done_writing(ch, sid)
        raise RecordingWriteError(path, exc, removed=False) from None
    ch.send("open", sid, str(path), recording_id, name, blueprint)
    return StreamRef(ch, sid, path)


def _done_writing(ch: Any, sid: int) -> None:
    """Forget that stream ``sid`` of ``ch`` writes its file."""
    with _writing_lock:
        for key, who in list(_writing.items()):
            if who == (id(ch), sid):
                del _writing[key]


def _close_stream(ref: StreamRef) -> None:
    """Finish the stream's file and wait for it; raise what went wrong (the file is then removed)."""
    try:
        err = ref.channel.close(ref.sid)
    finally:
        _done_writing(ref.channel, ref.sid)
    if err is not None:
        if err[0] != "error":  # not the writer's own removal: make sure no file claims to be good
            with contextlib.suppress(OSError):
                ref.path.unlink()
        _raise(ref.path, err, removed=True)


def _raise(path: Path, err: tuple[str, Any], *, removed: bool) -> None:
    kind, info = err
    if kind == "error":
        errno_, strerror = info
        raise RecordingWriteError(path, OSError(errno_, strerror), removed=removed)
    if kind == "ended":
        raise RecordingWriteError(path, OSError(info), removed=removed)
    raise RuntimeError(f"{path}: the recording's writer failed:\n{info}")


@functools.cache
def _rerun_version() -> str:
    """The rerun-sdk version the file is written with (from the package's metadata: rerun is not imported here)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("rerun-sdk")
    except PackageNotFoundError:
        return "unknown"


def _world_facts(world: Any) -> tuple[tuple[float, ...], str, int, dict[str, Any]]:
    """``(world.free_bounds(), world.to_toml(), key, scene_of(world))``, remembered for the last few worlds
    recorded in this process (``key`` names the scene in the writer).

    A few milliseconds each for a world of 50 obstacles, more for an imported map; ``ebapf compare``, a recorded
    sweep or a Gym environment that records each reset record the same world again. A world is frozen, so the
    entry of the very same object (an identity check, not equality) is always right.
    """
    with _WORLDS_LOCK:
        kept = _WORLDS.get(id(world))
        if kept is None or kept[0] is not world:
            kept = _WORLDS[id(world)] = (world, tuple(world.free_bounds()), world.to_toml(), next(_SCENE_KEYS),
                                         scene_of(world))
            while len(_WORLDS) > _WORLDS_KEPT:
                _WORLDS.popitem(last=False)
        _WORLDS.move_to_end(id(world))
        return kept[1], kept[2], kept[3], kept[4]


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", str(text)).strip("_") or "run"
