"""The writers: :class:`RerunRecorder` (one episode) and :class:`SharedRecording` (several in one file).

Also the stream setup (deterministic chunking, no wall-clock timeline) and the ``--record`` path check.
"""

from __future__ import annotations

import math
import os
import re
import threading
from collections import OrderedDict
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr

import ebapf_sim
from ebapf_sim.fileio import UnwritablePathError, check_writable
from ebapf_sim.recording import columns as col
from ebapf_sim.recording.blueprint import build_blueprint
from ebapf_sim.recording.buffer import BATCH_STEPS, FRAMES_MAX, Batch, FieldFrames, Rows, StepBuffer
from ebapf_sim.recording.sink import FileSink, RecordingWriteError
from ebapf_sim.recording.style import (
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
    C_ROBOT,
    C_SOURCE,
    C_START,
    FLEET_ROOT,
    FLIPPED,
    FORCE_M_PER_N,
    FORCE_MAX_M,
    FORCES,
    METRIC_LABELS,
    METRICS,
    ROOT_COLOURS,
    U_MAX_J,
    FieldGeometry,
    entity_path,
    join_path,
)
from ebapf_sim.recording.template import Template
from ebapf_sim.types import Event, FieldImage, StepRecord, VirtualSource, Viz

APP_ID = "ebapf_sim"
FLUSH_NUM_ROWS = 256
"""Rows the stream's batcher holds before it writes a chunk (see :func:`_new_stream`)."""
_EVENT_LEVELS = {"equilibrium": rr.TextLogLevel.WARN, "contact": rr.TextLogLevel.ERROR,
                 "gave_up": rr.TextLogLevel.WARN, "timeout": rr.TextLogLevel.WARN,
                 "interrupted": rr.TextLogLevel.WARN}
_TERMINAL_KINDS = ("goal_reached", "timeout")
# the occasional entities' constant parts, converted once (see ebapf_sim.recording.template)
_T_SOURCES = Template(rr.Points2D([(0.0, 0.0)], radii=0.12, colors=[C_SOURCE], draw_order=35, labels=[""]))
_T_SOURCE_RADII = Template(rr.Ellipses2D(centers=[(0.0, 0.0)], half_sizes=[(1.0, 1.0)], line_radii=0.015,
                                         colors=[C_SOURCE], draw_order=35))
_T_CLEAR = Template(rr.Clear(recursive=True))
_T_EVENT = Template(rr.TextLog("", level=rr.TextLogLevel.INFO))  # an event row: this, and its kind (AnyValues)
_Y_UP = rr.Transform3D(scale=[1.0, -1.0, 1.0])  # logged static on the 2D view's top entities: the world y-up
_WORLDS: OrderedDict[int, tuple[Any, tuple[float, ...], str]] = OrderedDict()
_WORLDS_KEPT = 4
_WORLDS_LOCK = threading.Lock()  # recorders may begin in several threads at once
SNAPSHOT_EVERY = 5
"""A forgetting map's ``/map/occupancy`` snapshot is logged at most every this many steps (when it changed)."""
_NO_CELLS = np.zeros((0, 2))
_ROOT_RE = re.compile(r"[A-Za-z0-9_.-]+(/[A-Za-z0-9_.-]+)*")


class RecordingPathError(UnwritablePathError):
    """A ``--record`` path that cannot be written (the message is one line naming the path)."""


def check_record_path(path: str | os.PathLike) -> Path:
    """Validate a recording path before an episode starts.

    Args:
        path: the ``.rrd`` file to write (it may exist; it is overwritten; ``~`` is expanded).

    Returns:
        The path as a :class:`~pathlib.Path`.

    Raises:
        RecordingPathError: the path cannot be written (see :func:`~ebapf_sim.fileio.check_writable`)
            or does not end in ``.rrd``.
    """
    try:
        p = check_writable(Path(path).expanduser())
    except UnwritablePathError as exc:
        raise RecordingPathError(str(exc)) from None
    if p.suffix != ".rrd":
        raise RecordingPathError(f"{p}: a recording path must end in .rrd")
    return p


def default_record_path(world_name: str, controller: str, seed: int) -> Path:
    """``{world}_{controller}_seed{seed}.rrd`` in the current directory (unsafe characters -> ``_``)."""
    return Path(f"{_slug(world_name)}_{_slug(controller)}_seed{seed}.rrd")


def default_recording_id(world_name: str, controller: str, seed: int) -> str:
    """The recording id used when none is given: the same episode always gets the same id."""
    return f"{_slug(world_name)}_{_slug(controller)}_seed{seed}"


class RerunRecorder:
    """Records one episode to a Rerun ``.rrd`` file (implements the ``Recorder`` protocol).

    Per-step data is buffered into preallocated numpy arrays and sent with ``send_columns`` every
    ``batch_steps`` steps and at the end, so memory stays flat on long runs; images are recorded only
    when they change, throttled by ``field_every``. Images, events and source changes wait for the
    same batches (at most :data:`~ebapf_sim.recording.buffer.FRAMES_MAX` images): nothing is logged
    row by row while the episode runs (see :mod:`ebapf_sim.recording.buffer`).

    Example:
        >>> with RerunRecorder("run.rrd") as rec:                      # doctest: +SKIP
        ...     run_episode(world, "ebapf", seed=0, recorder=rec)

    Args:
        path: the ``.rrd`` file (checked with :func:`check_record_path`; the file is created at
            :meth:`begin`). Ignored when ``stream`` is given.
        recording_id: defaults to :func:`default_recording_id` of the episode.
        field_every: fewest steps between two field images caused by grid changes.
        entity_root: prefix of every entity path (``""``: paths start at ``/``).
        stream: log into this existing stream (see :class:`SharedRecording`); :meth:`end` then
            flushes but does not disconnect it, and no blueprint or file is set up.
        blueprint: embed the default blueprint in the file.
        u_max: top of the potential's colour and height range (J); ``None`` (the default): 1.1 times
            the potential at the robot in the first field image (at least 1 J), so the start is just below
            the top of the range on any world (30 J at the paper worlds' scale, more on a big map).
        batch_steps: steps buffered between two ``send_columns`` batches.
        color: RGBA of the robot and its path (default orange).
    """

    def __init__(self, path: str | os.PathLike | None, *, recording_id: str | None = None, field_every: int = 100,
                 entity_root: str = "", stream: rr.RecordingStream | None = None, blueprint: bool = True,
                 u_max: float | None = None, batch_steps: int = BATCH_STEPS,
                 color: tuple[int, int, int, int] = C_ROBOT):
        if field_every < 1:
            raise ValueError("field_every: must be >= 1")
        if u_max is not None and not (math.isfinite(u_max) and u_max > 0):
            raise ValueError("u_max: must be a finite number > 0")
        self.path = None if stream is not None or path is None else check_record_path(path)
        if self.path is None and stream is None:
            raise ValueError("a path or a stream is required")
        self.recording_id = recording_id
        self.field_every = int(field_every)
        self.root = entity_root.strip("/")
        if self.root and not _ROOT_RE.fullmatch(self.root):
            raise ValueError(f"entity_root {entity_root!r}: use letters, digits, '_', '-', '.' (and '/')")
        self._u_max_given = None if u_max is None else float(u_max)
        self.batch_steps = int(batch_steps)
        self.color = color
        self._blueprint = blueprint
        self._stream = stream
        self._owns_stream = stream is None
        self._sink: FileSink | None = None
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
        self._frames: FieldFrames | None = None  # the field images not sent yet (None before the first)
        self._events = Rows(self._p("events"), _T_EVENT, extra="kind")
        self._sources = Rows(self._p("sources"), _T_SOURCES)
        self._source_radii = Rows(self._p("source_radius"), _T_SOURCE_RADII)
        self._source_clears = Rows(self._p("sources"), _T_CLEAR)
        self._last_step = -1
        self._last_time = 0.0
        self._dt = None
        self._goal = (0.0, 0.0)
        self._bounds: tuple[float, ...] | None = None
        self._view: tuple[float, ...] | None = None
        self._lw = 0.02  # line radius (m), set from the view at begin()
        self._viz_last: dict[tuple[str, str], Any] = {}
        self._robot = 0  # which robot of the world this recorder draws
        self._members: list[RerunRecorder] = []  # a [[robots]] world: one recorder per robot, into this stream
        self._mover_rows: list[tuple[int, float, np.ndarray]] = []  # per step: the movers' positions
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
    def stream(self) -> rr.RecordingStream | None:
        """The recording stream (created at :meth:`begin` unless one was given)."""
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
        self._view = _world_facts(world)[0]  # the view frames the free space (a ROS map's unknown border is not)
        self._forget = bool(meta.get("forget", False))
        member = bool(FLEET_ROOT.fullmatch(self.root))
        fleet = ([join_path(self.root, f"robots/{k}").lstrip("/") for k in range(len(world.agents))]
                 if world.multi_robot and not member else [])
        if self._owns_stream:
            self._stream = _new_stream(self.recording_id)
            bp = (build_blueprint(fleet or [self.root], world.bounds, self._view, trail_map=not self._forget)
                  if self._blueprint else None)
            self._sink = _open_sink(self.path)
            self._sink.attach(self._stream, default_blueprint=bp)
            self._stream.send_recording_name(f"{world.name} / {controller} / seed {seed}")
        self._begun = True
        if fleet:  # the scene: each robot's recorder logs below /robots/K, robot 0's also the scene's world
            self._bounds = tuple(world.bounds)
            self._send_properties(world, controller, seed, params)
            robots = meta.get("robots") or [{} for _ in fleet]
            for k, root in enumerate(fleet):
                member = RerunRecorder(None, recording_id=self.recording_id, field_every=self.field_every,
                                       entity_root=root, stream=self._stream, blueprint=False,
                                       u_max=self._u_max_given, batch_steps=self.batch_steps,
                                       color=ROOT_COLOURS[k % len(ROOT_COLOURS)])
                member.begin(world, {"controller": robots[k].get("controller", controller), "seed": seed,
                                     "params": robots[k].get("params", params), "forget": self._forget,
                                     "robot": k})
                self._members.append(member)
            return
        self._robot = int(meta.get("robot", 0))
        self._logs_movers = bool(world.movers) and self._robot == 0
        goal = world.agents[self._robot].goal.position
        self._goal = (float(goal[0]), float(goal[1]))
        self._bounds = tuple(world.bounds)
        self._send_properties(world, controller, seed, params)
        self._log_static(world)
        self._buf = StepBuffer(self.batch_steps, int(world.sensor.rays))

    def robot(self, k: int) -> RerunRecorder:
        """Robot ``k``'s recorder in a ``[[robots]]`` world (after :meth:`begin`); this one otherwise."""
        if not self._members:
            if k != 0:
                raise IndexError(f"robot {k}: this recording has one robot")
            return self
        return self._members[k]

    def log_step(self, rec: StepRecord) -> None:
        """Buffer one step, and its image, events and source changes if it has any (all sent per batch)."""
        buf = self._buf
        if buf is None or self._closed:  # a fleet's own recorder has no buffer: its robots' recorders do
            raise RuntimeError("log_step before begin() or after close()" if not self._members
                               else "a [[robots]] world's steps go to recorder.robot(k)")
        if self._logs_movers and rec.movers is not None:
            self._mover_rows.append((rec.step, rec.time_s, rec.movers.copy()))
        self._last_step, self._last_time = rec.step, rec.time_s
        self._grid = grid = rec.grid
        if rec.field is not None:
            if self._frames is None and self._u_max_given is None:
                self._set_u_max(rec.field, rec.position)
            self._log_field(rec.step, rec.time_s, rec.field)
        trace = rec.trace
        if trace.sources_changed:
            self._log_sources(rec.step, rec.time_s, trace.sources)
        for event in trace.events:
            self._log_event(event, rec.time_s)
        if trace.viz is not None:
            self._log_viz(rec.step, rec.time_s, trace.viz)
        if self._forget or grid.n_occupied != self._occ_n:  # (the common case, no new cell, without a call)
            buf.append(rec, self._known_cells(grid, rec.step))
        else:
            buf.append(rec, _NO_CELLS)
        if buf.n == buf.cap:
            self._flush()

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
            self._stream.send_property(self._prop("result"), rr.AnyValues(**_plain(deterministic)))
        finally:
            self.close()

    def close(self) -> None:
        """Send what is buffered and finalise the file (idempotent).

        A recorder writing into a shared stream only flushes its buffer. Raises
        :class:`~ebapf_sim.recording.sink.RecordingWriteError` when the file could not be written
        completely; the file is then removed.
        """
        if self._closed:
            return
        self._closed = True
        if not self._begun:
            return
        try:
            self._flush()
        finally:
            if self._owns_stream and self._stream is not None:
                self._stream.disconnect()
                if self._sink is not None:
                    self._sink.finish()

    # -- static content -------------------------------------------------------------------------
    def _p(self, key: str) -> str:
        return entity_path(key, self.root)

    def _prop(self, name: str) -> str:
        return f"{self.root}.{name}" if self.root else name

    def _send_properties(self, world: Any, controller: str, seed: int, params: dict[str, Any]) -> None:
        s = self._stream
        if FLEET_ROOT.fullmatch(self.root):  # a robot of a scene: the scene has sent the run
            if params:
                s.send_property(self._prop("params"), rr.AnyValues(**_plain(params)))
            return
        run = {"world": world.name, "world_source": str(world.source), "controller": controller, "seed": seed,
               "version": ebapf_sim.__version__, "rerun_version": rr.__version__,
               "recording_id": self.recording_id, "entity_root": self.root, "field_every": self.field_every,
               "u_max": self._u_max_given or 0.0, "force_m_per_n": FORCE_M_PER_N, "force_max_m": FORCE_MAX_M}
        run["world_toml"] = _world_facts(world)[1]
        s.send_property(self._prop("run"), rr.AnyValues(**_plain(run)))
        if params:
            s.send_property(self._prop("params"), rr.AnyValues(**_plain(params)))

    def _log_static(self, world: Any) -> None:
        s, p = self._stream, self._p
        xmin, ymin, xmax, ymax = world.bounds
        vx0, vy0, vx1, vy1 = self._view
        span = max(vx1 - vx0, vy1 - vy0)  # what the view frames sets the line widths
        lw = self._lw = span / 1000.0  # line radius: 0.02 m (0.04 m wide) in a 20 m world
        member = bool(FLEET_ROOT.fullmatch(self.root))
        scene = not member or self._robot == 0  # who logs the world itself
        if member:  # y-up once per robot subtree, and once for the scene's world
            base = FLEET_ROOT.fullmatch(self.root).group(1) or ""
            tops = ["/" + self.root] + ([join_path(base, "world")] if scene else [])
        else:
            tops = [join_path(self.root, t) for t in FLIPPED]
        for top in tops:
            s.log(top, _Y_UP, static=True)
        if scene:
            s.log(p("bounds"), rr.LineStrips2D([[[xmin, ymin], [xmax, ymin], [xmax, ymax], [xmin, ymax], [xmin, ymin]]],
                                                radii=lw, colors=[C_BOUNDS], draw_order=10), static=True)
            polys = [np.vstack([np.asarray(ring, float), np.asarray(ring[:1], float)])
                     for o in world.obstacles for ring in o.rings]  # outer rings, then holes
            s.log(p("obstacles"), [col.polylines2d(rr.LineStrips2D.descriptor_strips(), polys)],
                  rr.LineStrips2D.from_fields(radii=lw, colors=[C_OBSTACLE], draw_order=10), static=True)
            for m, mover in enumerate(world.movers):  # the outline about its reference point, moved every step
                ring = mover.outline((0.0, 0.0))
                s.log(f"{p('movers')}/{m}", rr.LineStrips2D([np.vstack([ring, ring[:1]])], radii=1.5 * lw,
                                                            colors=[C_MOVER], draw_order=12), static=True)
        agent = world.agents[self._robot]
        r = agent.robot.radius_m
        label = f"{self._robot}: " if member else ""
        s.log(p("start"), rr.Points2D([agent.robot.start], radii=0.5 * r, colors=[C_START], labels=[f"{label}start"],
                                      draw_order=11), static=True)
        tol = agent.goal.tolerance_m
        s.log(p("goal"), rr.Points2D([agent.goal.position], radii=0.5 * r, colors=[C_GOAL], labels=[f"{label}goal"],
                                     draw_order=11),
              rr.Ellipses2D(centers=[agent.goal.position], half_sizes=[[tol, tol]], line_radii=lw,
                            colors=[C_GOAL], draw_order=11), static=True)
        s.log(p("robot"), rr.Points2D.from_fields(radii=r, colors=[self.color], draw_order=30), static=True)
        s.log(p("path"), rr.LineStrips2D.from_fields(radii=lw, colors=[self.color[:3] + (200,)], draw_order=20),
              static=True)
        s.log(p("scan"), rr.LineStrips2D.from_fields(radii=lw / 4, colors=[C_RAY], draw_order=15), static=True)
        s.log(p("hits"), rr.Points2D.from_fields(radii=1.5 * lw, colors=[C_HIT], draw_order=16), static=True)
        cell = float(self._cell) if isinstance(self._cell, int | float) and self._cell > 0 else 0.1
        # known cells: at least 1.5 line widths, so that walls read on a big map too
        s.log(p("occupancy"), rr.Points2D.from_fields(radii=max(0.5 * cell, 1.5 * lw), colors=[C_OCCUPIED],
                                                      draw_order=-10), static=True)
        for key in FORCES:
            s.log(p(key), rr.Arrows2D.from_fields(radii=lw, colors=[C_FORCE[key]], draw_order=40), static=True)
        label = f"{self.root}: " if self.root else ""
        for name in METRICS:
            colour = self.color if self.root else C_METRIC[name]  # shared files: one colour per run
            s.log(p(name), rr.SeriesLines(names=label + METRIC_LABELS[name], colors=[colour], widths=1.5),
                  static=True)
        s.log(p("gradient"), rr.Arrows2D.from_fields(radii=0.75 * lw, colors=[C_GRADIENT], draw_order=5), static=True)
        if not member:  # a fleet's robots have no 3D surface (their maps differ; the 2D view shows each field)
            s.log(p("surface"), rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
            s.log(p("surface_robot"), rr.Points3D.from_fields(radii=r, colors=[self.color]), static=True)

    # -- occasional content ---------------------------------------------------------------------
    def _at(self, step: int, time_s: float) -> None:
        self._stream.set_time("step", sequence=step)
        self._stream.set_time("sim_time", duration=time_s)

    def _frames_for(self, f: FieldImage) -> FieldFrames:
        """Where images of ``f``'s shape wait (sub-grids and templates made, static transforms logged, once)."""
        frames = self._frames
        key = (f.u.shape, f.x0, f.y0, f.cell_m)
        if frames is not None and frames.geometry.key == key:
            return frames
        if frames is not None:  # another shape (a new grid): the images of the old one go first
            self._send(frames.batches(self.root, self._buf, self._has_surface))
        shape, x0, y0, cell = key
        g = FieldGeometry(shape, x0, y0, cell, self.u_max)
        s = self._stream
        s.log(self._p("potential"), rr.Transform3D(translation=[x0, y0, 0.0], scale=[cell, cell, 1.0]), static=True)
        if self._has_surface:
            s.log(self._p("surface"), rr.Mesh3D.from_fields(triangle_indices=g.triangles), static=True)
        # what the images of this shape share (format, colour range, arrow origins), converted once
        q = np.zeros(shape, np.uint8)
        potential = Template(rr.DepthImage(q, meter=255.0 / self.u_max, colormap="viridis", depth_range=[0, 255],
                                           draw_order=-20))
        gradient = Template(rr.Arrows2D(origins=g.arrow_origins, vectors=g.arrow_origins))
        surface = Template(rr.Mesh3D.from_fields(vertex_positions=g.surface_vertices(q),
                                                 vertex_colors=g.surface_colours(q)))
        self._frames = frames = FieldFrames(g, self.u_max, potential, gradient, surface)
        return frames

    @property
    def _has_surface(self) -> bool:
        """Whether this recorder draws the 3D surface (a fleet's robots do not: their maps differ)."""
        return not FLEET_ROOT.fullmatch(self.root)

    def _set_u_max(self, f: FieldImage, pos: np.ndarray) -> None:
        """The automatic colour range: 1.1 x the potential at the robot in the first image (>= 1 J)."""
        h, w = f.u.shape
        ix = min(max(int((float(pos[0]) - f.x0) / f.cell_m), 0), w - 1)
        iy = min(max(int((float(pos[1]) - f.y0) / f.cell_m), 0), h - 1)
        u = float(f.u[iy, ix])
        self.u_max = max(1.0, 1.1 * u) if math.isfinite(u) else U_MAX_J
        self._stream.send_property(self._prop("field"), rr.AnyValues(u_max_j=self.u_max))

    def _log_field(self, step: int, time_s: float, f: FieldImage) -> None:
        """Keep the image for the next batch (sent earlier when :data:`FRAMES_MAX` are waiting)."""
        self._last_field_step = step
        self._grid_dirty = False
        frames = self._frames_for(f)
        frames.add(step, time_s, self._buf.n, f)
        if len(frames) >= FRAMES_MAX:
            self._send(frames.batches(self.root, self._buf, self._has_surface))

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
            self._source_clears.add(step, time_s)
            return
        self._sources.add(step, time_s, positions=[tuple(src.position) for src in sources],
                          labels=[f"source {src.ident}" for src in sources])
        self._source_radii.add(step, time_s, centers=[tuple(src.spawn_point) for src in sources],
                               half_sizes=[(src.radius_m, src.radius_m) for src in sources])

    def _log_viz(self, step: int, time_s: float, viz: Viz) -> None:
        """Log a controller's own drawings (``ControlTrace.viz``) under ``/controller/NAME``.

        Circles become ``Ellipses2D``, points ``Points2D`` (labelled with the name), text a
        ``TextDocument``. Each entity is logged only when its value changes, and cleared when it
        becomes empty.
        """
        for kind, entries in (("circles", viz.circles), ("points", viz.points), ("text", viz.text)):
            for name, value in entries:
                key = (kind, name)
                if self._viz_last.get(key) == value:
                    continue
                self._viz_last[key] = value
                self._at(step, time_s)
                path = join_path(self.root, f"controller/{name}")
                if not value:
                    self._stream.log(path, rr.Clear(recursive=False))
                elif kind == "circles":
                    arr = np.asarray(value, float).reshape(-1, 3)
                    self._stream.log(path, rr.Ellipses2D(centers=arr[:, :2], half_sizes=np.repeat(arr[:, 2:3], 2, 1),
                                                         line_radii=self._lw, colors=[C_CONTROLLER], draw_order=33))
                elif kind == "points":
                    self._stream.log(path, rr.Points2D(np.asarray(value, float).reshape(-1, 2), radii=5.0 * self._lw,
                                                       colors=[C_CONTROLLER], labels=[name], draw_order=34))
                else:
                    self._stream.log(path, rr.TextDocument(str(value)))

    def _log_event(self, event: Event, time_s: float) -> None:
        x, y = event.position
        text = f"{event.kind} at ({x:.2f}, {y:.2f})" + (f": {event.detail}" if event.detail else "")
        self._events.add(event.step, time_s, text=text, level=_EVENT_LEVELS.get(event.kind, rr.TextLogLevel.INFO),
                         kind=event.kind)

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

    # -- batched per-step content -----------------------------------------------------------------
    def _flush(self) -> None:
        """Send everything waiting: the images (first: they give the rows their surface), the steps, the
        events and the sources. Built and cleared before sending, so that an interrupt during the send
        cannot make close() send the same rows again."""
        buf = self._buf
        batches: list[Batch] = []
        if self._frames is not None:
            batches += self._frames.batches(self.root, buf, self._has_surface)
        if buf is not None and buf.n:
            batches += buf.batches(self.root)
            buf.clear()
        for rows in (self._events, self._sources, self._source_radii, self._source_clears):
            batches += rows.batches()
        self._send(batches)
        self._flush_movers()
        sink = self._sink
        if sink is not None and sink.error is not None:
            self._failed = True
            sink.check()

    def _send(self, batches: list[Batch]) -> None:
        skip = "" if self._has_surface else entity_path("surface_robot", self.root)  # a fleet's robots: no surface
        for entity, indexes, columns in batches:
            if entity != skip:
                self._stream.send_columns(entity, indexes, columns)

    def _flush_movers(self) -> None:
        rows, self._mover_rows = self._mover_rows, []
        if not rows:
            return
        steps = np.array([r[0] for r in rows], np.int64)
        times = np.array([r[1] for r in rows], np.float64)
        pos = np.stack([r[2] for r in rows])  # (T, M, 2)
        index = [rr.TimeColumn("step", sequence=steps), rr.TimeColumn("sim_time", duration=times)]
        for m in range(pos.shape[1]):
            xyz = np.column_stack([pos[:, m, :], np.zeros(len(rows))])
            self._stream.send_columns(f"{self._p('movers')}/{m}", index, rr.Transform3D.columns(translation=xyz))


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
        self._stream = _new_stream(recording_id)
        self._sink = _open_sink(self.path)
        self._sink.attach(self._stream)
        self._recorders: list[RerunRecorder] = []
        self._closed = False

    @property
    def stream(self) -> rr.RecordingStream:
        return self._stream

    def recorder(self, entity_root: str, **kwargs: Any) -> RerunRecorder:
        """A recorder writing below ``/{entity_root}`` into this recording."""
        root = entity_root.strip("/")
        if not root or any(r.root == root for r in self._recorders):
            raise ValueError(f"entity_root {entity_root!r}: must be non-empty and unique in the recording")
        kwargs.setdefault("field_every", self.field_every)
        kwargs.setdefault("color", ROOT_COLOURS[len(self._recorders) % len(ROOT_COLOURS)])
        rec = RerunRecorder(self.path, recording_id=self.recording_id, entity_root=root, stream=self._stream,
                            blueprint=False, **kwargs)
        self._recorders.append(rec)
        return rec

    def close(self) -> None:
        """Flush every recorder, send the blueprint, and finalise the file (idempotent)."""
        if self._closed:
            return
        self._closed = True
        try:
            for rec in self._recorders:
                rec.close()
            first = next((r for r in self._recorders if r.bounds is not None), None)
            if self._blueprint and first is not None:
                self._stream.send_blueprint(build_blueprint([r.root for r in self._recorders], first.bounds,
                                                            first.view_bounds))
        finally:
            self._stream.disconnect()
            self._sink.finish()

    def __enter__(self) -> SharedRecording:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _open_sink(path: Path) -> FileSink:
    """The file a recording writes (:class:`RecordingWriteError` when it cannot even be created)."""
    try:
        return FileSink(path)
    except OSError as exc:
        raise RecordingWriteError(path, exc, removed=False) from None


def _new_stream(recording_id: str) -> rr.RecordingStream:
    """An explicit stream with deterministic chunking and no wall-clock timeline.

    The batcher flushes on size or on :data:`FLUSH_NUM_ROWS` rows, never on a timer (a timer makes
    the chunking depend on wall-clock time). The row limit bounds memory: small rows (sources,
    events) are undercounted by the byte threshold and would otherwise pile up in the batcher.
    """
    config = rr.ChunkBatcherConfig(flush_tick=1e6, flush_num_rows=FLUSH_NUM_ROWS)
    stream = rr.RecordingStream(APP_ID, recording_id=recording_id, batcher_config=config)
    stream.set_log_time_enabled(False)
    return stream


def _world_facts(world: Any) -> tuple[tuple[float, ...], str]:
    """``(world.free_bounds(), world.to_toml())``, remembered for the last few worlds recorded in this process.

    A few milliseconds each for a world of 50 obstacles, more for an imported map; ``ebapf compare``, a recorded
    sweep or a Gym environment that records each reset record the same world again. A world is frozen, so the
    entry of the very same object (an identity check, not equality) is always right.
    """
    with _WORLDS_LOCK:
        kept = _WORLDS.get(id(world))
        if kept is None or kept[0] is not world:
            kept = _WORLDS[id(world)] = (world, tuple(world.free_bounds()), world.to_toml())
            while len(_WORLDS) > _WORLDS_KEPT:
                _WORLDS.popitem(last=False)
        _WORLDS.move_to_end(id(world))
        return kept[1], kept[2]


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", str(text)).strip("_") or "run"


def _plain(values: dict[str, Any]) -> dict[str, Any]:
    """Values rerun can store as properties: numbers, bools and strings; None dropped, others str()."""
    out: dict[str, Any] = {}
    for k, v in values.items():
        if v is None:
            continue
        if isinstance(v, np.generic):
            v = v.item()
        if isinstance(v, float) and not math.isfinite(v):
            v = str(v)
        out[str(k)] = v if isinstance(v, bool | int | float | str) else str(v)
    return out
