"""Rerun recordings of episodes (``.rrd`` files): the only package that imports rerun, and only where a
recording is written.

Modules, in the episode's process (no rerun): :mod:`~ebapf_sim.recording.recorder` (the recorders, the
path check), :mod:`~ebapf_sim.recording.buffer` (what waits for the next hand-over: steps, images, events,
sources, drawings; each step copied in by :mod:`~ebapf_sim.recording.capture`),
:mod:`~ebapf_sim.recording.channel` (how hand-overs reach the writer) and :mod:`~ebapf_sim.recording.style`
(entity paths, colours, scales, field sub-grids). Where the file is written
(the writer process, :mod:`~ebapf_sim.recording.serve`, or this process): :mod:`~ebapf_sim.recording.writer`
(streams, files, static world, properties), :mod:`~ebapf_sim.recording.encode`,
:mod:`~ebapf_sim.recording.columns` and :mod:`~ebapf_sim.recording.template` (the ``send_columns``
columns), :mod:`~ebapf_sim.recording.sink` (the file) and :mod:`~ebapf_sim.recording.blueprint` (the viewer
layout). :mod:`~ebapf_sim.recording.reader` reads files back. Everything public is importable from here
(the names that need rerun on first use).

:class:`RerunRecorder` implements the :class:`~ebapf_sim.types.Recorder` protocol. It keeps each step in
plain arrays and hands them over every :data:`BATCH_STEPS` steps to a **writer process**, started the first
time a process records and kept for its next recordings, which builds the columns, encodes and writes the
file on the machine's other core while the episode goes on (``EBAPF_RECORD_WRITER=inline``: in the episode's
own process, the same file). ``end()``/``close()`` return when the file is finished and synced. Each
episode gets its own explicit ``rr.RecordingStream`` (no global rerun state, so parallel workers each write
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
``/map/occupancy``              Points2D, the centres of the occupied cells that       when cells
                                became known at this step (red; the blueprint shows    are added
                                the whole history up to the cursor: the known map)
``/field/potential``            DepthImage of the total potential U, quantised to u8:  on change [1]
                                pixel value v means U = v * u_max / 255 (J); fixed
                                colour range [0, u_max] (viridis), clipped above;
                                ``u_max`` is the recording property ``field.u_max_j``
                                (``run.u_max`` is 0 unless it was given)
``/field/gradient``             Arrows2D of -grad U on a sub-grid                      on change [1]
``/field/surface``              Mesh3D of U on a sub-grid (at most 64 vertices a side),  on change [1]
                                height ``min(U, u_max) / u_max * SURFACE_HEIGHT_FRAC *
                                world span`` (m), viridis vertex colours
``/field/surface/robot``        Points3D, the robot on that surface                    every step
``/sources``                    Points2D, the active virtual sources                   on change [2]
``/sources/radius``             Ellipses2D, the circle of radius R round each spawn    on change [2]
                                point (cleared with ``Clear(recursive=True)``)
``/controller/NAME``            a controller's own drawings, ``ControlTrace.viz`` (a   on change
                                :class:`~ebapf_sim.types.Viz`): circles (Ellipses2D),
                                points (Points2D), text (TextDocument); e.g. ``ebapf_plus``'s
                                ``/controller/path`` (its planned path)
``/events``                     TextLog (+ a ``kind`` component), one row per Event    on event
``/world/movers/K``             LineStrips2D, mover K's outline about its reference    static, and
                                point, moved by a Transform3D translation              every step
==============================  =====================================================  =============

A forgetting map (``map_forget``, a world that moves) logs ``/map/occupancy`` as snapshots of every known
cell (at most every :data:`~ebapf_sim.recording.recorder.SNAPSHOT_EVERY` steps, when it changed), shown
latest-at. In a ``[[robots]]`` world robot ``K`` is recorded below ``/robots/K`` with the sub-paths of
``/robot`` (``/robots/K``, ``/robots/K/path``, ``/robots/K/scan``, ...), its own start, goal, map, field
image, metrics, sources, controller drawings and events below it, no 3D surface, and the scene at ``/world``
(see :data:`~ebapf_sim.recording.style.FLEET_ROOT`); ``recorder.robot(K)`` is robot ``K``'s sink.

[1] at step 0, whenever the sources change, and when the known grid changed and at least
``field_every`` steps have passed since the last field.
[2] whenever ``trace.sources_changed``.
[3] one row per step ``0 .. steps-1`` (the pose at which the step was sensed), plus the final pose at
``steps`` when the episode ended at the goal or by timeout (``/robot``, ``/robot/path``,
``/field/surface/robot`` and ``/metrics/distance_to_goal`` only); the other per-step entities stop
at ``steps-1``.

Sizes: about 1.2 KB per step with 36 rays, plus about 50 KB per field image (5,000 steps of
``u_trap`` with EB-APF: 6 MB). Everything is streamed: per-step data, and the images, events and source
changes of those steps, leave the episode's process every :data:`BATCH_STEPS` steps (images also when
:data:`~ebapf_sim.recording.buffer.FRAMES_MAX` are waiting) and the writer sends them as ``send_columns``
chunks of :data:`~ebapf_sim.recording.writer.CHUNK_STEPS` steps, each row what logging it alone would have
held. A process that is killed loses at most the steps it had not handed over: the writer finishes every
file it was writing when its input ends.

Images: cell ``(iy, ix)`` of a field or of the grid is pixel (row ``iy``, column ``ix``); the
image's own ``Transform3D(translation=[x0, y0, 0], scale=[cell, cell, 1])`` puts it over
``[x0 + ix*cell, x0 + (ix+1)*cell] x [y0 + iy*cell, ...]`` in world metres.

Orientation: Rerun's 2D view is y-down. The top-level 2D entities ``world``, ``map``, ``field``,
``robot`` and ``sources`` each carry a static ``Transform3D(scale=[1, -1, 1])``, so the world
shows y-up in the 2D view (whose origin is ``/``); all data below them is in world metres. The 3D
view's origin is ``/field/surface``, so the flip does not apply there.

Precision: rerun stores positions as float32, so a trajectory read back equals
``trajectory.astype(np.float32)`` exactly; scalars are float64 and round-trip exactly.

Determinism: the same episode gives the same recording (fixed recording id, chunking that follows the
steps and the writer's messages, not wall-clock time, no ``log_time``, no wall time in the properties),
written by the writer process or inline, so two recordings of one episode pass ``rerun rrd compare``.
"""

from ebapf_sim.recording.buffer import BATCH_STEPS
from ebapf_sim.recording.channel import WRITER_ENV
from ebapf_sim.recording.recorder import (
    RecordingPathError,
    RerunRecorder,
    SharedRecording,
    check_record_path,
    default_record_path,
    default_recording_id,
)
from ebapf_sim.recording.sink import RecordingWriteError
from ebapf_sim.recording.style import (
    APP_ID,
    ENTITY_PATHS,
    FORCE_M_PER_N,
    FORCE_MAX_M,
    GRADIENT_REF_N,
    METRICS,
    SURFACE_HEIGHT_FRAC,
    U_MAX_J,
    entity_path,
    force_arrows,
    grid_triangles,
    viridis,
)

# these import rerun: on first use only (the episode's process never needs rerun to record)
_LAZY = {"build_blueprint": "blueprint", "RecordingData": "reader", "RecordingReadError": "reader",
         "read_component": "reader", "read_recording": "reader"}

__all__ = [
    "APP_ID", "BATCH_STEPS", "ENTITY_PATHS", "FORCE_MAX_M", "FORCE_M_PER_N", "GRADIENT_REF_N", "METRICS",
    "SURFACE_HEIGHT_FRAC", "U_MAX_J", "WRITER_ENV", "RecordingData", "RecordingPathError", "RecordingReadError",
    "RecordingWriteError",
    "RerunRecorder", "SharedRecording",
    "build_blueprint", "check_record_path", "default_record_path", "default_recording_id", "entity_path",
    "force_arrows", "grid_triangles", "read_component", "read_recording", "viridis",
]


def __getattr__(name: str):
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'ebapf_sim.recording' has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(f"ebapf_sim.recording.{module}"), name)
    globals()[name] = value
    return value
