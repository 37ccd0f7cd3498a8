"""What a recording keeps in the episode's process until it is handed to the writer: per-step rows in
preallocated arrays, field images, events, source changes and controller drawings (plain numpy and
Python values: no rerun here).

Logging a row with ``rr.log`` costs 50-250 us of Python in rerun, sending a whole column about 0.1 ms:
so nothing is logged row by row while the episode runs. A step's data is written into arrays
(:class:`StepBuffer`); a field image, an event, a change of the sources or of a controller drawing is kept
as it came. Every :data:`BATCH_STEPS` steps, and at the end, all of it leaves as one :class:`Batch` for
the writer (:mod:`ebapf_sim.recording.writer`), which turns it into ``send_columns`` columns
(:mod:`ebapf_sim.recording.encode`); images also leave when :data:`FRAMES_MAX` are waiting.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ebapf_sim.recording.style import FORCES, METRICS, FieldGeometry
from ebapf_sim.types import FieldImage, StepRecord

BATCH_STEPS = 250
"""Steps buffered before they are handed to the writer. The writer works while the episode runs, so this
bounds what is left for it to do when the episode ends (and what a killed process can lose); the writer
joins the batches into chunks of :data:`~ebapf_sim.recording.writer.CHUNK_STEPS` steps (a 20,000-step episode:
80 batches, 20 chunks per entity). A full batch leaves when the next step comes (the last one with the final
pose)."""
FRAMES_MAX = 32
"""Field images kept at most before they are handed over (each holds a copy of its potential: 64 KB at
128 x 128)."""

# the columns of one step's row in Steps.rows: step, time, x, y, the forces' (x, y), the metrics
_STEP, _TIME, _POS = 0, 1, slice(2, 4)
_FORCES = slice(4, 4 + 2 * len(FORCES))
_METRICS = 4 + 2 * len(FORCES)
_NCOL = _METRICS + len(METRICS)
# a row as StepBuffer.append keeps it: the velocity where the speed and |F| go (the writer works them out: metrics_of)
_SPEED, _FORCE = _METRICS + METRICS.index("speed"), _METRICS + METRICS.index("force")
assert (_SPEED, _FORCE, _NCOL) == (_METRICS + 1, _METRICS + 2, 16)  # the layout put_step writes
assert FORCES[-1] == "f_total"


@dataclass
class Steps:
    """The rows of a batch of steps (see :class:`StepBuffer`): ``rows`` ``(n, columns)`` (the velocity where the
    speed and ``|F|`` go: :func:`metrics_of` works them out), the beams' end
    points ``ends`` ``(m, rays, 2)`` float32 and hit mask ``hit`` of its ``m`` steps (``n - 1`` when the last row
    is a final pose, else ``n``), the cells added (``occ``, ``occ_len[i]`` of them at row ``i``), whether the
    last row is a final pose, and the last position before the batch."""

    rows: np.ndarray
    ends: np.ndarray
    hit: np.ndarray
    occ: np.ndarray
    occ_len: np.ndarray
    final_pose: bool
    prev: np.ndarray | None


@dataclass
class Frames:
    """Field images of one shape (``key`` = ``(shape, x0, y0, cell)``), in order: their steps, times, the step
    buffer's row each was logged before, each one's potential ``u`` ``(ny, nx)`` (as the image had it) and force
    at the arrow sub-grid ``ax``, ``ay`` (one array per image: the writer stacks them); ``u_max`` their colour
    range (J)."""

    key: tuple
    u_max: float
    steps: np.ndarray
    times: list[float]
    rows: np.ndarray
    u: list[np.ndarray]
    ax: list[np.ndarray]
    ay: list[np.ndarray]


@dataclass
class Batch:
    """Everything one hand-over carries, in the order the writer sends it: the image groups (first: they give
    the rows their surfaces), the steps, the events ``(step, time, text, kind)``, the sources' rows ``(step,
    time, fields)`` and clears ``(step, time)``, the controller drawings ``(step, time, kind, name, value)``
    and the movers' positions ``(step, time, (M, 2))``."""

    frames: list[Frames] = field(default_factory=list)
    steps: Steps | None = None
    events: list[tuple] = field(default_factory=list)
    sources: list[tuple] = field(default_factory=list)
    source_clears: list[tuple] = field(default_factory=list)
    viz: list[tuple] = field(default_factory=list)
    movers: list[tuple] = field(default_factory=list)

    def __bool__(self) -> bool:
        return bool(self.frames or self.steps is not None or self.events or self.sources or self.source_clears
                    or self.viz or self.movers)


class StepBuffer:
    """The steps of the next batch, in preallocated arrays: per step one compiled call
    (:func:`~ebapf_sim.recording.capture.put_step`) writes its scalars (step, time, position, the four forces, the
    distance to the goal, the velocity, the clearance) into a row and its beams' end points (float32) and hit
    mask, and a copy of the cells it added is kept; :meth:`take` hands the arrays of a batch over and starts new
    ones (the speed and |F| are the writer's: :func:`metrics_of`).

    Nothing of a step is kept by reference: its values are copied when it comes (keeping the step's own
    objects alive for a batch slows every phase of the loop down).
    """

    def __init__(self, capacity: int, rays: int):
        from ebapf_sim.recording.capture import put_step  # (compiled: numba, which the writer process never loads)

        self._put = put_step
        self.cap, self.rays = capacity, rays
        self.prev: np.ndarray | None = None  # the last position of the previous batch
        self._new()

    def _new(self) -> None:
        self._rows = np.empty((self.cap + 1, _NCOL))  # (+1: a final pose after a full batch)
        self._ends = np.empty((self.cap, self.rays, 2), np.float32)
        self._hits = np.empty((self.cap, self.rays), bool)
        self._cells: list[np.ndarray] = []  # the cells added (copies), with the row that added them
        self._cell_rows: list[int] = []
        self.final_pose = False  # the last row is a final pose (append_pose): only the pose, path and distance
        self.n = 0

    def append(self, rec: StepRecord, new_cells: np.ndarray) -> None:
        """One step, with the centres of the occupied cells that became known at it (a view: copied here)."""
        if self.n >= self.cap or self.final_pose:
            raise RuntimeError("the step buffer is full: take() its batch first")
        tr, scan = rec.trace, rec.scan
        self._put(self._rows, self._ends, self._hits, self.n, rec.step, rec.time_s, rec.position, tr.f_att, tr.f_rep,
                  tr.f_src, tr.f_total, rec.distance_to_goal_m, rec.velocity, rec.true_clearance_m, scan.points,
                  scan.hit)
        if new_cells.shape[0]:
            self._add_cells(new_cells)
        self.n += 1

    def _add_cells(self, cells: np.ndarray) -> None:
        self._cells.append(np.array(cells, np.float64))
        self._cell_rows.append(self.n)

    def append_pose(self, step: int, time_s: float, pos: np.ndarray, dist: float,
                    new_cells: np.ndarray | None = None) -> None:
        """A row with only the pose, the distance to the goal and the cells seen there (the final state)."""
        if self.final_pose:
            raise RuntimeError("a batch has one final pose")
        row = self._rows[self.n]
        row[:] = math.nan
        row[_STEP], row[_TIME], row[_POS] = step, time_s, (float(pos[0]), float(pos[1]))
        row[_METRICS] = dist
        if new_cells is not None and new_cells.shape[0]:
            self._add_cells(new_cells)
        self.final_pose = True
        self.n += 1

    def last_position(self) -> tuple[float, float]:
        if self.n:
            r = self._rows[self.n - 1]
            return (float(r[2]), float(r[3]))
        p = self.prev
        return (math.nan, math.nan) if p is None else (float(p[0]), float(p[1]))

    def take(self) -> Steps | None:
        """The rows so far as arrays (``None`` if there are none); the buffer starts again with new ones."""
        n = self.n
        if not n:
            return None
        rows = self._rows[:n]
        m = n - self.final_pose
        ends, hit = self._ends[:m], self._hits[:m]
        occ_len = np.zeros(n, np.int64)
        for row, cells in zip(self._cell_rows, self._cells, strict=True):
            occ_len[row] = cells.shape[0]
        occ = np.concatenate(self._cells) if self._cells else np.zeros((0, 2))
        out = Steps(rows, ends, hit, occ, occ_len, self.final_pose, self.prev)
        self.prev = rows[n - 1, _POS].copy()
        self._new()
        return out


def metrics_of(rows: np.ndarray) -> np.ndarray:
    """A batch's metrics ``(n, len(METRICS))`` as the writer logs them, from its rows: each row's velocity -> its
    speed, ``f_total`` -> ``|F|`` (``math.hypot``, as each step's own would have been)."""
    out = rows[:, _METRICS:_NCOL].copy()
    fx, fy = _FORCES.stop - 2, _FORCES.stop - 1
    out[:, _SPEED - _METRICS] = list(map(math.hypot, rows[:, _SPEED].tolist(), rows[:, _FORCE].tolist()))
    out[:, _FORCE - _METRICS] = list(map(math.hypot, rows[:, fx].tolist(), rows[:, fy].tolist()))
    return out


class FrameBuffer:
    """Field images waiting to be handed over, all of one shape.

    An image costs two copies when it comes (the potential, and the force at the arrow sub-grid); the
    quantisation, the arrows and the surfaces are the writer's (:func:`~ebapf_sim.recording.encode.frame_values`).
    """

    def __init__(self, geometry: FieldGeometry, u_max: float):
        self.geometry, self.u_max = geometry, u_max
        self._frames: list[tuple[int, float, int, np.ndarray, np.ndarray, np.ndarray]] = []

    def __len__(self) -> int:
        return len(self._frames)

    def add(self, step: int, time_s: float, row: int, image: FieldImage) -> None:
        """An image logged at ``step``, before the step buffer's row ``row`` (copies: the image is the
        controller's)."""
        g = self.geometry
        self._frames.append((step, time_s, row, np.array(image.u), g.arrow_samples(image.fx),
                             g.arrow_samples(image.fy)))

    def take(self) -> Frames | None:
        """The images so far (``None`` if there are none): one array each, stacked by the writer."""
        frames, self._frames = self._frames, []
        if not frames:
            return None
        return Frames(self.geometry.key, self.u_max, np.array([f[0] for f in frames], np.int64), [f[1] for f in frames],
                      np.array([f[2] for f in frames], np.int64), [f[3] for f in frames], [f[4] for f in frames],
                      [f[5] for f in frames])


def scene_of(world: Any) -> dict[str, Any]:
    """What the writer draws of a world, as plain values: its name, source, bounds, obstacle rings (outer rings
    then holes), mover outlines about their reference points, and per robot its start, radius, goal and
    tolerance (the free-space view and the world's TOML are added by the recorder, cached)."""
    return {
        "name": world.name, "source": str(world.source), "bounds": tuple(float(v) for v in world.bounds),
        "rings": [np.asarray(ring, float) for o in world.obstacles for ring in o.rings],
        "movers": [np.asarray(m.outline((0.0, 0.0)), float) for m in world.movers],
        "agents": [(tuple(map(float, a.robot.start)), float(a.robot.radius_m), tuple(map(float, a.goal.position)),
                    float(a.goal.tolerance_m)) for a in world.agents],
    }


def plain(values: dict[str, Any]) -> dict[str, Any]:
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
