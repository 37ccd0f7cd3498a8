"""Rerun recordings of episodes (``.rrd`` files): the only module that imports rerun.

:class:`RerunRecorder` implements the :class:`~ebapf_sim.types.Recorder` protocol. Each episode
gets its own explicit ``rr.RecordingStream`` (no global rerun state, so parallel workers each write
their own file), saved to the file before anything is logged, with a blueprint embedded so that
``rerun FILE.rrd`` opens ready to read. :class:`SharedRecording` puts several episodes (e.g. the
controllers of ``ebapf compare``) under one stream, each below its own entity root.
:func:`read_recording` reads a file back into numpy arrays (for tests and goldens).

Timelines: ``step`` (sequence) and ``sim_time`` (duration, s). No wall-clock ``log_time``.

Entity paths (each prefixed by ``/{entity_root}`` when a root is given), see :data:`ENTITY_PATHS`:

==============================  =====================================================  =============
path                            content                                                when
==============================  =====================================================  =============
``/world/bounds``               LineStrips2D, the border rectangle                     static
``/world/obstacles``            LineStrips2D, closed polygon outlines                  static
``/world/start``                Points2D, the start                                    static
``/world/goal``                 Points2D + Ellipses2D (circle of the goal tolerance)   static
``/robot``                      Points2D, a disc of the robot's radius                 every step [3]
``/robot/path``                 LineStrips2D, one segment per step (the blueprint      every step
                                shows the whole history up to the cursor)
``/robot/scan``                 LineStrips2D, one ray per beam, sensor -> end point    every step
``/robot/scan/hits``            Points2D, the beams' hit points                        every step
``/robot/forces/attractive``    Arrows2D at the robot, :data:`FORCE_M_PER_N` m per N,  every step
``/robot/forces/repulsive``     capped at :data:`FORCE_MAX_M` (the direction is
``/robot/forces/source``        always exact; ``/metrics/force`` gives |F|)
``/robot/forces/total``
``/metrics/distance_to_goal``   Scalars (m)                                            every step
``/metrics/speed``              Scalars (m/s)                                          every step
``/metrics/force``              Scalars, |-grad U| at the robot (N)                    every step
``/metrics/clearance``          Scalars, true clearance to the nearest wall (m)        every step
``/map/occupancy``              SegmentationImage, 1 = known occupied cell (red),      on change [1]
                                0 = free or unknown (transparent)
``/field/potential``            DepthImage of the total potential U, quantised to u8:  on change [1]
                                pixel value v means U = v * u_max / 255 (J); fixed
                                colour range [0, u_max] (viridis), clipped above
``/field/gradient``             Arrows2D of -grad U on a sub-grid                      on change [1]
``/field/surface``              Mesh3D of U on a sub-grid (at most 64 vertices a side),  on change [1]
                                height ``min(U, u_max) / u_max * SURFACE_HEIGHT_FRAC *
                                world span`` (m), viridis vertex colours
``/field/surface/robot``        Points3D, the robot on that surface                    every step
``/sources``                    Points2D, the active virtual sources                   on change [2]
``/sources/radius``             Ellipses2D, the circle of radius R round each spawn    on change [2]
                                point (cleared with ``Clear(recursive=True)``)
``/controller/NAME``            a controller's own state from ``ControlTrace.extra``   on change
                                ``["viz"]``: circles (Ellipses2D), points (Points2D),
                                text (TextDocument); e.g. ``ebapf_plus``'s
                                ``/controller/minima``, ``/controller/followed_point``
``/events``                     TextLog (+ a ``kind`` component), one row per Event    on event
==============================  =====================================================  =============

[1] at step 0, whenever the sources change, and when the known grid changed and at least
``field_every`` steps have passed since the last field; the occupancy also at the end.
[2] whenever ``trace.sources_changed``.
[3] one row per step ``0 .. steps-1`` (the pose at which the step was sensed), plus the final pose at
``steps`` when the episode ended at the goal or by timeout (``/robot``, ``/robot/path``,
``/field/surface/robot`` and ``/metrics/distance_to_goal`` only); the other per-step entities stop
at ``steps-1``.

Sizes: about 1.2 KB per step with 36 rays, plus about 50 KB per field image (5,000 steps of
``u_trap`` with EB-APF: 6 MB). Everything is streamed: per-step data leaves memory every
:data:`BATCH_STEPS` steps.

Images: cell ``(iy, ix)`` of a field or of the grid is pixel (row ``iy``, column ``ix``); the
image's own ``Transform3D(translation=[x0, y0, 0], scale=[cell, cell, 1])`` puts it over
``[x0 + ix*cell, x0 + (ix+1)*cell] x [y0 + iy*cell, ...]`` in world metres.

Orientation: Rerun's 2D view is y-down. The top-level 2D entities ``world``, ``map``, ``field``,
``robot`` and ``sources`` each carry a static ``Transform3D(scale=[1, -1, 1])``, so the world
shows y-up in the 2D view (whose origin is ``/``); all data below them is in world metres. The 3D
view's origin is ``/field/surface``, so the flip does not apply there.

Precision: rerun stores positions as float32, so a trajectory read back equals
``trajectory.astype(np.float32)`` exactly; scalars are float64 and round-trip exactly.

Determinism: the same episode gives the same recording (fixed recording id, chunking that does not
depend on wall-clock time, no ``log_time``, no wall time in the properties), so two recordings of
one episode pass ``rerun rrd compare``.
"""

from __future__ import annotations

import contextlib
import math
import os
import re
from collections import Counter
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import rerun as rr
import rerun.blueprint as rrb
from rerun.chunk import RrdReader

import ebapf_sim
from ebapf_sim.types import Event, FieldImage, StepRecord, VirtualSource

APP_ID = "ebapf_sim"
U_MAX_J = 30.0
"""Default top of the potential's colour range (J); higher values are clipped."""
FORCE_M_PER_N = 0.5
"""Length of a force arrow per newton (m/N)."""
FORCE_MAX_M = 2.0
"""Longest force arrow (m); stronger forces are drawn at this length."""
GRADIENT_REF_N = 2.0
"""A -grad U arrow is full length (0.8 x the arrow spacing) at this |F| (N), shorter below it."""
GRADIENT_ARROWS_PER_SIDE = 25
SURFACE_VERTICES_PER_SIDE = 64
SURFACE_HEIGHT_FRAC = 0.4
"""Height of the surface at ``u_max``, as a fraction of the world's larger side."""
BATCH_STEPS = 1000
"""Steps buffered before they are sent with ``send_columns`` (fewer, larger chunks keep the file's
footer index, which rerun holds in memory until the file is closed, small)."""
FLUSH_NUM_ROWS = 256
"""Rows the stream's batcher holds before it writes a chunk (see :func:`_new_stream`)."""

ENTITY_PATHS: dict[str, str] = {
    "bounds": "world/bounds", "obstacles": "world/obstacles", "start": "world/start", "goal": "world/goal",
    "robot": "robot", "path": "robot/path", "scan": "robot/scan", "hits": "robot/scan/hits",
    "f_att": "robot/forces/attractive", "f_rep": "robot/forces/repulsive", "f_src": "robot/forces/source",
    "f_total": "robot/forces/total",
    "distance_to_goal": "metrics/distance_to_goal", "speed": "metrics/speed", "force": "metrics/force",
    "clearance": "metrics/clearance",
    "occupancy": "map/occupancy", "potential": "field/potential", "gradient": "field/gradient",
    "surface": "field/surface", "surface_robot": "field/surface/robot",
    "sources": "sources", "source_radius": "sources/radius", "events": "events",
}
"""Every entity the recorder writes, relative to its entity root."""

METRICS = ("distance_to_goal", "speed", "force", "clearance")
_METRIC_LABELS = {"distance_to_goal": "distance to goal (m)", "speed": "speed (m/s)", "force": "|F| (N)",
                  "clearance": "clearance (m)"}
_FORCES = ("f_att", "f_rep", "f_src", "f_total")
_C_CONTROLLER = (80, 200, 255, 255)  # controller-specific state (``ControlTrace.extra["viz"]``)
_FLIPPED = ("world", "map", "field", "robot", "sources", "controller")
_EVENT_LEVELS = {"equilibrium": rr.TextLogLevel.WARN, "contact": rr.TextLogLevel.ERROR,
                 "gave_up": rr.TextLogLevel.WARN, "timeout": rr.TextLogLevel.WARN,
                 "interrupted": rr.TextLogLevel.WARN}
_TERMINAL_KINDS = ("goal_reached", "timeout")

# Colours (RGBA).
_C_BOUNDS = (150, 150, 150, 255)
_C_OBSTACLE = (255, 255, 255, 255)
_C_START = (120, 190, 255, 255)
_C_GOAL = (60, 220, 90, 255)
_C_ROBOT = (255, 140, 0, 255)
_C_RAY = (120, 170, 255, 60)
_C_HIT = (255, 90, 60, 255)
_C_FORCE = {"f_att": (60, 220, 90, 255), "f_rep": (255, 70, 70, 255), "f_src": (230, 60, 230, 255),
            "f_total": (255, 255, 255, 255)}
_C_SOURCE = (230, 60, 230, 255)
_C_METRIC = {"distance_to_goal": (60, 220, 90, 255), "speed": (255, 210, 40, 255), "force": (120, 170, 255, 255),
             "clearance": (255, 90, 60, 255)}
_C_OCCUPIED = (230, 0, 0, 255)
_C_GRADIENT = (255, 255, 255, 150)
_ROOT_COLOURS = ((255, 140, 0, 255), (80, 200, 255, 255), (240, 80, 200, 255), (140, 230, 90, 255))

# matplotlib's viridis at 0, 0.1, ..., 1 (the viewer's "viridis"), for the surface's vertex colours.
_VIRIDIS = np.array([[68, 1, 84], [72, 36, 117], [65, 68, 135], [53, 95, 141], [42, 120, 142], [33, 145, 140],
                     [34, 168, 132], [68, 191, 112], [122, 209, 81], [189, 223, 38], [253, 231, 37]], np.float32)
_STRIP_TYPE = rr.components.LineStrip2DBatch([]).as_arrow_array().type
_ROOT_RE = re.compile(r"[A-Za-z0-9_.-]+(/[A-Za-z0-9_.-]+)*")


class RecordingPathError(ValueError):
    """A ``--record`` path that cannot be written (the message is one line naming the path)."""


def check_record_path(path: str | os.PathLike) -> Path:
    """Validate a recording path before an episode starts.

    Args:
        path: the ``.rrd`` file to write (it may exist; it is overwritten).

    Returns:
        The path as a :class:`~pathlib.Path`.

    Raises:
        RecordingPathError: the path does not end in ``.rrd``, is a directory, its parent does not
            exist or is not a writable directory, or the file exists and is not writable.
    """
    p = Path(path).expanduser()
    if p.is_dir():
        raise RecordingPathError(f"{p}: is a directory, expected a .rrd file path")
    if p.suffix != ".rrd":
        raise RecordingPathError(f"{p}: a recording path must end in .rrd")
    parent = p.parent
    if not parent.exists():
        raise RecordingPathError(f"{p}: directory {parent} does not exist")
    if not parent.is_dir():
        raise RecordingPathError(f"{p}: {parent} is not a directory")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise RecordingPathError(f"{p}: directory {parent} is not writable")
    if p.exists() and not os.access(p, os.W_OK):
        raise RecordingPathError(f"{p}: file is not writable")
    return p


def default_record_path(world_name: str, controller: str, seed: int) -> Path:
    """``{world}_{controller}_seed{seed}.rrd`` in the current directory (unsafe characters -> ``_``)."""
    return Path(f"{_slug(world_name)}_{_slug(controller)}_seed{seed}.rrd")


def default_recording_id(world_name: str, controller: str, seed: int) -> str:
    """The recording id used when none is given: the same episode always gets the same id."""
    return f"{_slug(world_name)}_{_slug(controller)}_seed{seed}"


def entity_path(key: str, root: str = "") -> str:
    """The absolute entity path of ``key`` (a key of :data:`ENTITY_PATHS`) under ``root``."""
    return _join(root, ENTITY_PATHS[key])


# ---------------------------------------------------------------------------------------------
# The recorder
# ---------------------------------------------------------------------------------------------
class RerunRecorder:
    """Records one episode to a Rerun ``.rrd`` file (implements the ``Recorder`` protocol).

    Per-step data is buffered into preallocated numpy arrays and sent with ``send_columns`` every
    ``batch_steps`` steps and at the end, so memory stays flat on long runs; images are logged only
    when they change, throttled by ``field_every``.

    Example:
        >>> with RerunRecorder("run.rrd") as rec:                      # doctest: +SKIP
        ...     run_episode(world, "ebapf", seed=0, recorder=rec)

    Args:
        path: the ``.rrd`` file (checked with :func:`check_record_path`; the file is created at
            :meth:`begin`). Ignored when ``stream`` is given.
        recording_id: defaults to :func:`default_recording_id` of the episode.
        field_every: fewest steps between two field/occupancy images caused by grid changes.
        entity_root: prefix of every entity path (``""``: paths start at ``/``).
        stream: log into this existing stream (see :class:`SharedRecording`); :meth:`end` then
            flushes but does not disconnect it, and no blueprint or file is set up.
        blueprint: embed the default blueprint in the file.
        u_max: top of the potential's colour and height range (J).
        batch_steps: steps buffered between two ``send_columns`` batches.
        color: RGBA of the robot and its path (default orange).
    """

    def __init__(self, path: str | os.PathLike | None, *, recording_id: str | None = None, field_every: int = 100,
                 entity_root: str = "", stream: rr.RecordingStream | None = None, blueprint: bool = True,
                 u_max: float = U_MAX_J, batch_steps: int = BATCH_STEPS,
                 color: tuple[int, int, int, int] = _C_ROBOT):
        if field_every < 1:
            raise ValueError("field_every: must be >= 1")
        if not (math.isfinite(u_max) and u_max > 0):
            raise ValueError("u_max: must be a finite number > 0")
        self.path = None if stream is not None or path is None else check_record_path(path)
        if self.path is None and stream is None:
            raise ValueError("a path or a stream is required")
        self.recording_id = recording_id
        self.field_every = int(field_every)
        self.root = entity_root.strip("/")
        if self.root and not _ROOT_RE.fullmatch(self.root):
            raise ValueError(f"entity_root {entity_root!r}: use letters, digits, '_', '-', '.' (and '/')")
        self.u_max = float(u_max)
        self.batch_steps = int(batch_steps)
        self.color = color
        self._blueprint = blueprint
        self._stream = stream
        self._owns_stream = stream is None
        self._begun = False
        self._closed = False
        self._reset_state()

    def _reset_state(self) -> None:
        self._buf: _StepBuffer | None = None
        self._last_field_step = -(10**9)
        self._grid_dirty = False
        self._last_occ_step = -(10**9)
        self._occ_version = -1
        self._grid = None
        self._geom: _FieldGeometry | None = None
        self._zgrid: np.ndarray | None = None  # the last potential image, quantised
        self._logged: Counter[Event] = Counter()  # events already in the log
        self._last_step = -1
        self._last_time = 0.0
        self._dt = None
        self._goal = (0.0, 0.0)
        self._bounds: tuple[float, ...] | None = None
        self._viz_last: dict[tuple[str, str], Any] = {}
        self._occ_frame: tuple | None = None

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
    def bounds(self) -> tuple[float, ...] | None:
        """The recorded world's bounds (known after :meth:`begin`)."""
        return self._bounds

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
        self._dt = params.get("dt")
        if self.recording_id is None:
            self.recording_id = default_recording_id(world.name, controller, seed)
        if self._owns_stream:
            self._stream = _new_stream(self.recording_id)
            bp = build_blueprint([self.root], world.bounds) if self._blueprint else None
            self._stream.save(self.path, default_blueprint=bp)
            self._stream.send_recording_name(f"{world.name} / {controller} / seed {seed}")
        self._begun = True
        self._goal = (float(world.goal.position[0]), float(world.goal.position[1]))
        self._bounds = tuple(world.bounds)
        self._send_properties(world, controller, seed, params)
        self._log_static(world)
        self._buf = _StepBuffer(self.batch_steps, int(world.sensor.rays))

    def log_step(self, rec: StepRecord) -> None:
        """Buffer one step; log events, sources and images right away when there are any."""
        if not self._begun or self._closed:
            raise RuntimeError("log_step before begin() or after close()")
        self._last_step, self._last_time = rec.step, rec.time_s
        self._grid = rec.grid
        if rec.field is not None:
            self._log_field(rec.step, rec.time_s, rec.field)
        if rec.grid.version != self._occ_version and (
                rec.field is not None or rec.step - self._last_occ_step >= self.field_every):
            self._log_occupancy(rec.step, rec.time_s, rec.grid)
        if rec.trace.sources_changed:
            self._log_sources(rec.step, rec.time_s, rec.trace.sources)
        for event in rec.trace.events:
            self._log_event(event, rec.time_s)
        viz = rec.trace.extra.get("viz") if rec.trace.extra else None
        if viz:
            self._log_viz(rec.step, rec.time_s, viz)
        assert self._buf is not None
        self._buf.append(rec, self._surface_z(rec.position))
        if self._buf.full:
            self._flush()

    def end(self, result: dict[str, Any], events: list[Event]) -> None:
        """Log the end events and final state, store the result, and close (own stream only)."""
        if not self._begun or self._closed:
            return
        try:
            self._log_final(result, events)
            self._flush()
            # without wall_time_s: the same episode gives the same recording (``rerun rrd compare`` passes)
            deterministic = {k: v for k, v in result.items() if k != "wall_time_s"}
            self._stream.send_property(self._prop("result"), rr.AnyValues(**_plain(deterministic)))
        finally:
            self.close()

    def close(self) -> None:
        """Send what is buffered and finalise the file (idempotent).

        A recorder writing into a shared stream only flushes its buffer.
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

    # -- static content -------------------------------------------------------------------------
    def _p(self, key: str) -> str:
        return entity_path(key, self.root)

    def _prop(self, name: str) -> str:
        return f"{self.root}.{name}" if self.root else name

    def _send_properties(self, world: Any, controller: str, seed: int, params: dict[str, Any]) -> None:
        s = self._stream
        run = {"world": world.name, "world_source": str(world.source), "controller": controller, "seed": seed,
               "version": ebapf_sim.__version__, "rerun_version": rr.__version__,
               "recording_id": self.recording_id, "entity_root": self.root, "field_every": self.field_every,
               "u_max": self.u_max, "force_m_per_n": FORCE_M_PER_N, "force_max_m": FORCE_MAX_M}
        with contextlib.suppress(Exception):
            run["world_toml"] = world.to_toml()
        s.send_property(self._prop("run"), rr.AnyValues(**_plain(run)))
        if params:
            s.send_property(self._prop("params"), rr.AnyValues(**_plain(params)))

    def _log_static(self, world: Any) -> None:
        s, p = self._stream, self._p
        xmin, ymin, xmax, ymax = world.bounds
        span = max(xmax - xmin, ymax - ymin)
        lw = span / 1000.0  # line radius: 0.02 m (0.04 m wide) in a 20 m world
        for top in _FLIPPED:
            s.log(_join(self.root, top), rr.Transform3D(scale=[1.0, -1.0, 1.0]), static=True)
        s.log(p("bounds"), rr.LineStrips2D([[[xmin, ymin], [xmax, ymin], [xmax, ymax], [xmin, ymax], [xmin, ymin]]],
                                            radii=lw, colors=[_C_BOUNDS], draw_order=10), static=True)
        polys = [np.vstack([np.asarray(o.vertices, float), np.asarray(o.vertices[:1], float)])
                 for o in world.obstacles]
        s.log(p("obstacles"), rr.LineStrips2D(polys, radii=lw, colors=[_C_OBSTACLE], draw_order=10), static=True)
        r = world.robot.radius_m
        s.log(p("start"), rr.Points2D([world.robot.start], radii=0.5 * r, colors=[_C_START], labels=["start"],
                                      draw_order=11), static=True)
        tol = world.goal.tolerance_m
        s.log(p("goal"), rr.Points2D([world.goal.position], radii=0.5 * r, colors=[_C_GOAL], labels=["goal"],
                                     draw_order=11),
              rr.Ellipses2D(centers=[world.goal.position], half_sizes=[[tol, tol]], line_radii=lw,
                            colors=[_C_GOAL], draw_order=11), static=True)
        s.log(p("robot"), rr.Points2D.from_fields(radii=r, colors=[self.color], draw_order=30), static=True)
        s.log(p("path"), rr.LineStrips2D.from_fields(radii=lw, colors=[self.color[:3] + (200,)], draw_order=20),
              static=True)
        s.log(p("scan"), rr.LineStrips2D.from_fields(radii=lw / 4, colors=[_C_RAY], draw_order=15), static=True)
        s.log(p("hits"), rr.Points2D.from_fields(radii=1.5 * lw, colors=[_C_HIT], draw_order=16), static=True)
        for key in _FORCES:
            s.log(p(key), rr.Arrows2D.from_fields(radii=lw, colors=[_C_FORCE[key]], draw_order=40), static=True)
        label = f"{self.root}: " if self.root else ""
        for name in METRICS:
            colour = self.color if self.root else _C_METRIC[name]  # shared files: one colour per run
            s.log(p(name), rr.SeriesLines(names=label + _METRIC_LABELS[name], colors=[colour], widths=1.5),
                  static=True)
        s.log(p("gradient"), rr.Arrows2D.from_fields(radii=0.75 * lw, colors=[_C_GRADIENT], draw_order=5), static=True)
        s.log(p("surface"), rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        s.log(p("surface_robot"), rr.Points3D.from_fields(radii=r, colors=[self.color]), static=True)

    # -- occasional content ---------------------------------------------------------------------
    def _at(self, step: int, time_s: float) -> None:
        self._stream.set_time("step", sequence=step)
        self._stream.set_time("sim_time", duration=time_s)

    def _geometry_for(self, shape: tuple[int, int], x0: float, y0: float, cell: float) -> _FieldGeometry:
        """The (cached) sub-grids of this image shape; logs the static image transforms once."""
        g = self._geom
        if g is not None and g.key == (shape, x0, y0, cell):
            return g
        g = self._geom = _FieldGeometry(shape, x0, y0, cell, self.u_max)
        t = rr.Transform3D(translation=[x0, y0, 0.0], scale=[cell, cell, 1.0])
        s = self._stream
        s.log(self._p("potential"), t, static=True)
        s.log(self._p("surface"), rr.Mesh3D.from_fields(triangle_indices=g.triangles), static=True)
        return g

    def _occupancy_frame(self, grid: Any) -> None:
        """Log the occupancy image's transform and colours once (the map's cells, not the field's pixels)."""
        key = (grid.occ.shape, grid.x0, grid.y0, grid.cell_m)
        if self._occ_frame == key:
            return
        self._occ_frame = key
        t = rr.Transform3D(translation=[grid.x0, grid.y0, 0.0], scale=[grid.cell_m, grid.cell_m, 1.0])
        self._stream.log(self._p("occupancy"), t, rr.AnnotationContext([(0, "free", (0, 0, 0, 0)),
                                                                        (1, "occupied", _C_OCCUPIED)]), static=True)

    def _log_field(self, step: int, time_s: float, f: FieldImage) -> None:
        self._last_field_step = step
        self._grid_dirty = False
        self._at(step, time_s)
        g = self._geometry_for(f.u.shape, f.x0, f.y0, f.cell_m)
        s = self._stream
        q = np.rint(np.clip(f.u, 0.0, self.u_max) * (255.0 / self.u_max)).astype(np.uint8)
        s.log(self._p("potential"), rr.DepthImage(q, meter=255.0 / self.u_max, colormap="viridis",
                                                  depth_range=[0, 255], draw_order=-20))
        s.log(self._p("gradient"), rr.Arrows2D(origins=g.arrow_origins, vectors=g.arrow_vectors(f)))
        self._zgrid = q
        s.log(self._p("surface"), rr.Mesh3D.from_fields(vertex_positions=g.surface_vertices(q),
                                                        vertex_colors=_VIRIDIS_LUT[q[g.surface_rows].reshape(-1)]))

    def _surface_z(self, pos: np.ndarray) -> float:
        """Height of the last surface under ``pos`` (0 before the first field)."""
        g, q = self._geom, self._zgrid
        if g is None or q is None:
            return 0.0
        return g.height_at(q, float(pos[0]), float(pos[1]))

    def _log_occupancy(self, step: int, time_s: float, grid: Any) -> None:
        self._occ_version = grid.version
        self._last_occ_step = step
        self._at(step, time_s)
        self._occupancy_frame(grid)
        # a copy: rerun may read the array later, on another thread, and the grid keeps changing
        self._stream.log(self._p("occupancy"), rr.SegmentationImage(grid.occ.astype(np.uint8), draw_order=-10))

    def _log_sources(self, step: int, time_s: float, sources: tuple[VirtualSource, ...]) -> None:
        self._at(step, time_s)
        s = self._stream
        if not sources:
            s.log(self._p("sources"), rr.Clear(recursive=True))
            return
        pos = [src.position for src in sources]
        s.log(self._p("sources"), rr.Points2D(pos, radii=0.12, colors=[_C_SOURCE], draw_order=35,
                                              labels=[f"source {src.ident}" for src in sources]))
        s.log(self._p("source_radius"), rr.Ellipses2D(
            centers=[src.spawn_point for src in sources], half_sizes=[[src.radius_m, src.radius_m] for src in sources],
            line_radii=0.015, colors=[_C_SOURCE], draw_order=35))

    def _log_viz(self, step: int, time_s: float, viz: dict[str, Any]) -> None:
        """Log a controller's own state (``ControlTrace.extra["viz"]``) under ``/controller/NAME``.

        ``viz`` maps ``"circles"`` to ``{name: ((x, y, r), ...)}``, ``"points"`` to
        ``{name: ((x, y), ...)}`` and ``"text"`` to ``{name: str}``; each entity is logged only when
        its value changes, and cleared when it becomes empty.
        """
        for kind, items in viz.items():
            for name, value in items.items():
                key = (kind, name)
                if self._viz_last.get(key) == value:
                    continue
                self._viz_last[key] = value
                self._at(step, time_s)
                path = _join(self.root, f"controller/{name}")
                if not value:
                    self._stream.log(path, rr.Clear(recursive=False))
                elif kind == "circles":
                    arr = np.asarray(value, float).reshape(-1, 3)
                    self._stream.log(path, rr.Ellipses2D(centers=arr[:, :2], half_sizes=np.repeat(arr[:, 2:3], 2, 1),
                                                         line_radii=0.02, colors=[_C_CONTROLLER], draw_order=33))
                elif kind == "points":
                    self._stream.log(path, rr.Points2D(np.asarray(value, float).reshape(-1, 2), radii=0.1,
                                                       colors=[_C_CONTROLLER], labels=[name], draw_order=34))
                elif kind == "text":
                    self._stream.log(path, rr.TextDocument(str(value)))

    def _log_event(self, event: Event, time_s: float) -> None:
        self._logged[event] += 1
        self._at(event.step, time_s)
        x, y = event.position
        text = f"{event.kind} at ({x:.2f}, {y:.2f})" + (f": {event.detail}" if event.detail else "")
        self._stream.log(self._p("events"), rr.TextLog(text, level=_EVENT_LEVELS.get(event.kind, rr.TextLogLevel.INFO)),
                         rr.AnyValues(kind=event.kind))

    def _log_final(self, result: dict[str, Any], events: list[Event]) -> None:
        """Events not logged yet (goal reached, timeout; an interruption) and the final pose."""
        seen = Counter(self._logged)
        fresh = []
        for e in events:
            if seen[e] > 0:
                seen[e] -= 1
            else:
                fresh.append(e)
        n = int(result.get("steps", self._last_step + 1))
        if result.get("outcome") == "interrupted" and not any(e.kind in _TERMINAL_KINDS for e in fresh):
            pos = self._buf.last_position() if self._buf is not None else (math.nan, math.nan)
            fresh.append(Event("interrupted", n, pos, f"interrupted after {n} steps"))
        for e in fresh:
            self._log_event(e, self._time_of(e.step))
        final = next((e for e in fresh if e.kind in _TERMINAL_KINDS and e.step == self._last_step + 1), None)
        if final is not None:
            self._buf.append_pose(final.step, self._time_of(final.step), np.asarray(final.position, float),
                                  math.dist(final.position, self._goal), self._surface_z(final.position))
        if self._grid is not None and self._grid.version != self._occ_version:
            self._log_occupancy(max(self._last_step, 0), self._last_time, self._grid)

    def _time_of(self, step: int) -> float:
        if self._dt is not None:
            return step * float(self._dt)
        return self._last_time / self._last_step * step if self._last_step > 0 else 0.0

    # -- batched per-step content -----------------------------------------------------------------
    def _flush(self) -> None:
        buf = self._buf
        if buf is None or buf.n == 0:
            return
        for entity, indexes, columns in buf.batches(self.root):
            self._stream.send_columns(entity, indexes, columns)
        buf.clear()


class _StepBuffer:
    """Preallocated per-step arrays, turned into ``send_columns`` batches."""

    def __init__(self, capacity: int, rays: int):
        self.cap, self.rays = capacity, rays
        self.step = np.zeros(capacity, np.int64)
        self.time = np.zeros(capacity, np.float64)
        self.pos = np.zeros((capacity, 2), np.float64)
        self.forces = np.zeros((len(_FORCES), capacity, 2), np.float64)
        self.metrics = np.full((len(METRICS), capacity), np.nan, np.float64)
        self.z = np.zeros(capacity, np.float64)
        self.ends = np.zeros((capacity, rays, 2), np.float64)
        self.hits = np.zeros((capacity * rays, 2), np.float64)
        self.hit_len = np.zeros(capacity, np.int64)
        self.has_scan = np.zeros(capacity, bool)
        self.n = 0
        self.nh = 0
        self.prev: np.ndarray | None = None  # the last position of the previous batch

    @property
    def full(self) -> bool:
        return self.n >= self.cap

    def append(self, rec: StepRecord, z: float) -> None:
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
        self.n = k + 1

    def append_pose(self, step: int, time_s: float, pos: np.ndarray, dist: float, z: float) -> None:
        """A row with only the pose and the distance to the goal (the final state)."""
        if self.full:
            raise RuntimeError("flush before append_pose")
        k = self.n
        self.step[k], self.time[k], self.pos[k], self.z[k] = step, time_s, pos, z
        self.metrics[:, k] = np.nan
        self.metrics[0, k] = dist
        self.hit_len[k] = 0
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
        if m == 0:
            return
        idx = every if m == n else _time_columns(steps[:m].copy(), times[:m].copy())
        pos = pos[:m]
        for i, name in enumerate(METRICS[1:], start=1):
            yield entity_path(name, root), idx, rr.Scalars.columns(scalars=metrics[i, :m].copy())
        for i, key in enumerate(_FORCES):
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


# ---------------------------------------------------------------------------------------------
# Several episodes in one file
# ---------------------------------------------------------------------------------------------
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
        self._stream.save(self.path)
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
        kwargs.setdefault("color", _ROOT_COLOURS[len(self._recorders) % len(_ROOT_COLOURS)])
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
            bounds = next((r.bounds for r in self._recorders if r.bounds is not None), None)
            if self._blueprint and self._recorders and bounds is not None:
                self._stream.send_blueprint(build_blueprint([r.root for r in self._recorders], bounds))
        finally:
            self._stream.disconnect()

    def __enter__(self) -> SharedRecording:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# ---------------------------------------------------------------------------------------------
# Blueprint
# ---------------------------------------------------------------------------------------------
def build_blueprint(roots: Sequence[str], bounds: Sequence[float]) -> rrb.Blueprint:
    """The layout embedded in every file.

    A 2D world view (world, map, field image and gradient, robot, path, scan, forces, sources) of
    every root overlaid, y up; a 3D view of each root's potential surface; the metrics; the event log.
    """
    xmin, ymin, xmax, ymax = bounds
    m = 0.03 * max(xmax - xmin, ymax - ymin)
    trail = rrb.VisibleTimeRanges(timeline="step", start=rrb.TimeRangeBoundary.infinite(),
                                  end=rrb.TimeRangeBoundary.cursor_relative(seq=0))
    contents = []
    for r in roots:
        contents += [_join(r, "world/**"), _join(r, "map/**"), _join(r, "field/potential"),
                     _join(r, "field/gradient"), _join(r, "robot/**"), _join(r, "sources/**"),
                     _join(r, "controller/**")]
    world = rrb.Spatial2DView(
        name="World", origin="/", contents=contents, background=[25, 25, 25],
        visual_bounds=rrb.VisualBounds2D(x_range=[xmin - m, xmax + m], y_range=[-(ymax + m), -(ymin - m)]),
        overrides={entity_path("path", r): trail for r in roots})
    cx, cy, span = 0.5 * (xmin + xmax), 0.5 * (ymin + ymax), max(xmax - xmin, ymax - ymin)
    surfaces = [rrb.Spatial3DView(
        name=f"Potential surface {r}".strip(), origin=entity_path("surface", r), background=[25, 25, 25],
        eye_controls=rrb.EyeControls3D(position=[xmin - 0.1 * span, ymin - 0.6 * span, 0.55 * span],
                                       look_target=[cx, cy, 0.0], eye_up=[0.0, 0.0, 1.0]))
        for r in roots]
    if len(roots) == 1:
        metrics = rrb.TimeSeriesView(name="Metrics", origin="/", contents=[_join(roots[0], "metrics/**")])
    else:  # one plot per metric, every run in it
        metrics = rrb.Tabs(*[rrb.TimeSeriesView(name=_METRIC_LABELS[m], origin="/",
                                                contents=[entity_path(m, r) for r in roots]) for m in METRICS])
    shown = ["loglevel", "body"] if len(roots) == 1 else ["entitypath", "loglevel", "body"]
    events = rrb.TextLogView(name="Events", origin="/", contents=[entity_path("events", r) for r in roots],
                             columns=rrb.archetypes.TextLogColumns(text_log_columns=shown))
    right = rrb.Vertical(surfaces[0] if len(surfaces) == 1 else rrb.Tabs(*surfaces), metrics, events,
                         row_shares=[4, 3, 2])
    return rrb.Blueprint(rrb.Horizontal(world, right, column_shares=[3, 2]), collapse_panels=True)


# ---------------------------------------------------------------------------------------------
# Drawing helpers (pure numpy)
# ---------------------------------------------------------------------------------------------
def force_arrows(forces: np.ndarray) -> np.ndarray:
    """Arrow vectors (m) of forces (N): :data:`FORCE_M_PER_N` m per N, at most :data:`FORCE_MAX_M` long."""
    f = np.asarray(forces, np.float64) * FORCE_M_PER_N
    n = np.hypot(f[:, 0], f[:, 1])
    scale = np.where(n > FORCE_MAX_M, FORCE_MAX_M / np.where(n > 0, n, 1.0), 1.0)
    return f * scale[:, None]


class _FieldGeometry:
    """Sub-grids of one field-image shape, computed once: arrow origins, surface vertices, triangles.

    Args:
        shape: ``(ny, nx)`` of the images.
        x0, y0, cell: the grid's origin and cell size (m).
        u_max: the top of the potential range (J); sets the surface's height scale.
    """

    def __init__(self, shape: tuple[int, int], x0: float, y0: float, cell: float, u_max: float):
        ny, nx = shape
        self.key = (tuple(shape), x0, y0, cell)
        self.x0, self.y0, self.cell, self.shape = x0, y0, cell, (ny, nx)
        a = max(1, math.ceil(max(nx, ny) / GRADIENT_ARROWS_PER_SIDE))
        self.arrow_rows = (slice(a // 2, None, a), slice(a // 2, None, a))
        self.arrow_length = 0.8 * a * cell
        self.arrow_origins = _cell_centres(np.arange(a // 2, ny, a), np.arange(a // 2, nx, a), x0, y0, cell)
        st = max(1, math.ceil(max(nx, ny) / SURFACE_VERTICES_PER_SIDE))
        self.surface_rows = (slice(None, None, st), slice(None, None, st))
        iy, ix = np.arange(0, ny, st), np.arange(0, nx, st)
        self.surface_xy = _cell_centres(iy, ix, x0, y0, cell).astype(np.float32)
        self.triangles = grid_triangles(iy.size, ix.size)
        self.z_per_level = SURFACE_HEIGHT_FRAC * max(nx, ny) * cell / 255.0  # height of one u8 level (m)

    def arrow_vectors(self, f: FieldImage) -> np.ndarray:
        """-grad U on the arrow sub-grid: length ``arrow_length * min(1, |F| / GRADIENT_REF_N)``."""
        fx = f.fx[self.arrow_rows].reshape(-1).astype(np.float64)
        fy = f.fy[self.arrow_rows].reshape(-1).astype(np.float64)
        mag = np.hypot(fx, fy)
        k = self.arrow_length * np.minimum(1.0, mag / GRADIENT_REF_N) / np.where(mag > 0, mag, 1.0)
        return np.column_stack([fx * k, fy * k])

    def surface_vertices(self, q: np.ndarray) -> np.ndarray:
        """Vertices ``(x, y, z)`` of the surface of a quantised potential image ``q`` (u8)."""
        z = q[self.surface_rows].reshape(-1, 1).astype(np.float32) * np.float32(self.z_per_level)
        return np.hstack([self.surface_xy, z])

    def height_at(self, q: np.ndarray, x: float, y: float) -> float:
        """Surface height of the cell holding ``(x, y)``."""
        ny, nx = self.shape
        ix = min(max(int((x - self.x0) / self.cell), 0), nx - 1)
        iy = min(max(int((y - self.y0) / self.cell), 0), ny - 1)
        return float(q[iy, ix]) * self.z_per_level


def _cell_centres(iy: np.ndarray, ix: np.ndarray, x0: float, y0: float, cell: float) -> np.ndarray:
    """World ``(x, y)`` of the cells ``iy x ix``, row-major ``(len(iy) * len(ix), 2)``."""
    gx, gy = np.meshgrid(x0 + (ix + 0.5) * cell, y0 + (iy + 0.5) * cell)
    return np.column_stack([gx.reshape(-1), gy.reshape(-1)])


def grid_triangles(rows: int, cols: int) -> np.ndarray:
    """Triangle indices (uint32, ``(2*(rows-1)*(cols-1), 3)``) of a row-major vertex grid."""
    i = np.arange(rows * cols, dtype=np.uint32).reshape(rows, cols)
    a, b, c, d = i[:-1, :-1], i[:-1, 1:], i[1:, :-1], i[1:, 1:]
    return np.concatenate([np.stack([a, b, d], -1).reshape(-1, 3), np.stack([a, d, c], -1).reshape(-1, 3)])


def viridis(t: np.ndarray) -> np.ndarray:
    """RGB uint8 colours of ``t`` in [0, 1] (clipped) on the viridis colormap."""
    t = np.clip(np.asarray(t, np.float32), 0.0, 1.0) * (len(_VIRIDIS) - 1)
    k = np.minimum(t.astype(np.int64), len(_VIRIDIS) - 2)
    w = (t - k)[..., None]
    return np.rint(_VIRIDIS[k] * (1 - w) + _VIRIDIS[k + 1] * w).astype(np.uint8)


_VIRIDIS_LUT = viridis(np.arange(256) / 255.0)
"""Colour of each quantised potential level (u8 -> RGB)."""


def _segments(a: np.ndarray, b: np.ndarray) -> pa.Array:
    """Line strips ``a[i] -> b[i]`` as an arrow array (the fast path for many two-point strips)."""
    pts = np.empty((a.shape[0], 2, 2), np.float32)
    pts[:, 0], pts[:, 1] = a, b
    values = rr.components.Position2DBatch(pts.reshape(-1, 2)).as_arrow_array()
    offsets = pa.array(np.arange(0, 2 * a.shape[0] + 1, 2, dtype=np.int32))
    return pa.ListArray.from_arrays(offsets, values, type=_STRIP_TYPE)


# ---------------------------------------------------------------------------------------------
# Reading recordings back
# ---------------------------------------------------------------------------------------------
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
        entity_root: the root of the episode to read (for :class:`SharedRecording` files).
    """
    root = entity_root.strip("/")
    reader = RrdReader(str(path))
    steps, times, rows = read_component(reader, entity_path("robot", root), "Points2D:positions")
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
                         events=_read_events(reader, entity_path("events", root)),
                         properties=_read_properties(reader, root))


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
        elif "." in name:
            continue
        rb = ch.to_record_batch()
        props[name] = {c: _first(rb.column(c).to_pylist()[-1]) for c in rb.schema.names
                       if not c.startswith("rerun.")}
    return props


# ---------------------------------------------------------------------------------------------
# Small helpers
# ---------------------------------------------------------------------------------------------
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


def _join(root: str, rel: str) -> str:
    return f"/{root}/{rel}" if root else f"/{rel}"


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", str(text)).strip("_") or "run"


def _first(value: Any) -> Any:
    while isinstance(value, list) and len(value) == 1:
        value = value[0]
    return value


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
