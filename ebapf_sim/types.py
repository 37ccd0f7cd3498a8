"""Plain records passed between the loop, the controllers and the recorder.

Nothing here imports pymunk or rerun: controllers and recorders only ever see these values.
Vectors are ``numpy`` arrays of shape ``(2,)`` in the world frame (m, m/s, N).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np

if TYPE_CHECKING:
    from ebapf_sim.grid import OccupancyGrid
    from ebapf_sim.sensors import Scan


@dataclass(frozen=True, slots=True)
class Event:
    """Something worth a line in the event log.

    ``kind`` is one of ``equilibrium``, ``source_injected``, ``source_vanished``, ``contact``,
    ``goal_reached``, ``gave_up``, ``timeout`` (controllers may add their own kinds).
    """

    kind: str
    step: int
    position: tuple[float, float]
    detail: str = ""
    data: tuple[tuple[str, float], ...] = ()

    def as_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "step": self.step, "x": self.position[0], "y": self.position[1],
                "detail": self.detail, **dict(self.data)}


@dataclass(frozen=True, slots=True)
class VirtualSource:
    """A virtual proximal repulsive source (EB-APF).

    ``spawn_point`` is where the robot was when the source was injected; ``radius_m`` is the
    placement radius R (the circle drawn around the spawn point).
    """

    ident: int
    position: tuple[float, float]
    spawn_point: tuple[float, float]
    radius_m: float
    gain: float
    influence_m: float
    born_step: int
    angle_deg: float = 0.0


@dataclass(frozen=True, slots=True)
class TaskInfo:
    """What a controller is told at reset: the task, not the world (the world is unknown)."""

    goal: np.ndarray
    goal_tolerance_m: float
    robot_radius_m: float
    robot_mass_kg: float
    max_speed_mps: float
    max_force_n: float
    dt_s: float
    bounds: tuple[float, float, float, float]
    sensor_range_m: float = 3.0
    """The range sensor's reach (m): a beam that hits nothing reports this range."""


@dataclass(slots=True)  # built every step: not frozen (3x cheaper to build); treat as read-only
class Observation:
    """What the controller sees at one control step."""

    step: int
    time_s: float
    position: np.ndarray
    velocity: np.ndarray
    scan: Scan
    grid: OccupancyGrid
    new_cells: int


@dataclass(slots=True)  # built every step: not frozen (3x cheaper to build); treat as read-only
class Command:
    """The controller's output: a force on the robot's centre, world frame, newtons.

    ``give_up`` asks the loop to end the episode (classical APF gives up at its first equilibrium).
    """

    force: np.ndarray
    give_up: bool = False


@dataclass(slots=True)  # built every step: not frozen (3x cheaper to build); treat as read-only
class ControlTrace:
    """Why the controller did what it did, for the recorder and for tests.

    Forces are the field's components at the robot (N): attractive, obstacle repulsion,
    virtual-source repulsion and their sum (the negative gradient of the total potential).
    ``extra`` holds controller-specific state for tests and analysis; ``viz`` is what the recorder
    draws of it (see :class:`Viz`).
    """

    f_att: np.ndarray
    f_rep: np.ndarray
    f_src: np.ndarray
    f_total: np.ndarray
    clearance_m: float
    equilibrium: bool = False
    events: tuple[Event, ...] = ()
    sources: tuple[VirtualSource, ...] = ()
    sources_changed: bool = False
    extra: dict[str, Any] = field(default_factory=dict)
    viz: Viz | None = None


@dataclass(frozen=True, slots=True)
class Viz:
    """A controller's own drawings, logged by the recorder under ``/controller/NAME`` when they change.

    Each mapping goes from an entity name to what is drawn there: ``circles`` as ``((x, y, r), ...)``
    (m), ``points`` as ``((x, y), ...)`` (m), ``text`` as one line. An empty tuple clears the entity.
    """

    circles: tuple[tuple[str, tuple[tuple[float, float, float], ...]], ...] = ()
    points: tuple[tuple[str, tuple[tuple[float, float], ...]], ...] = ()
    text: tuple[tuple[str, str], ...] = ()


@dataclass(frozen=True, slots=True)
class FieldImage:
    """The total potential and its negative gradient sampled on a regular grid of points.

    ``u[iy, ix]`` is the potential at world point ``(x0 + (ix + 0.5) * cell, y0 + (iy + 0.5) * cell)``
    (the centre of pixel ``(iy, ix)``; ``cell_m`` may be a multiple of the map's cell when the image is
    subsampled for display); ``fx``/``fy`` are the components of ``-grad U`` there (the very force the
    controller would use at that point).
    """

    u: np.ndarray
    fx: np.ndarray
    fy: np.ndarray
    x0: float
    y0: float
    cell_m: float


@dataclass(slots=True)  # built every step: not frozen (5x cheaper to build); treat as read-only
class StepRecord:
    """Everything the recorder may log about one step (after physics has advanced).

    The episode builds one every recorded step by position (``Episode._log_step``): a new field goes at the end.
    """

    step: int
    time_s: float
    position: np.ndarray
    velocity: np.ndarray
    scan: Scan
    command: Command
    trace: ControlTrace
    distance_to_goal_m: float
    true_clearance_m: float
    contacts: int
    grid: OccupancyGrid
    grid_changed: bool
    field: FieldImage | None = None
    movers: np.ndarray | None = None
    """The movers' reference points ``(M, 2)`` at this step (``None``: the world has none)."""


@runtime_checkable
class Controller(Protocol):
    """A controller turns observations into force commands. It never touches pymunk or rerun.

    ``params`` is its parameter dataclass (recorded with the episode's result and recording).
    """

    name: str
    params: Any

    def reset(self, *, rng: np.random.Generator, task: TaskInfo) -> None: ...

    def act(self, obs: Observation) -> tuple[Command, ControlTrace]: ...

    def field_image(self, obs: Observation) -> FieldImage | None: ...

    def counters(self) -> dict[str, int]:
        """Episode totals the result reports: at least ``equilibria`` and ``sources_injected``."""
        ...


class Recorder(Protocol):
    """A sink the episode calls: ``begin`` at reset, ``log_step`` after every step, ``end`` once.

    ``end`` gets the result and the events of the episode's end that no step carried (``goal_reached``
    or ``timeout``; none when the episode was interrupted).
    """

    def wants_field(self, step: int, grid_changed: bool, sources_changed: bool) -> bool: ...

    def begin(self, world: Any, meta: dict[str, Any]) -> None: ...

    def log_step(self, rec: StepRecord) -> None: ...

    def end(self, result: dict[str, Any], final_events: Sequence[Event] = ()) -> None: ...

    def robot(self, k: int) -> Recorder:
        """Robot ``k``'s sink in a ``[[robots]]`` world (its ``wants_field``/``log_step`` are called;
        ``begin``/``end`` only on this recorder)."""
        ...


class NullRecorder:
    """Records nothing (the default): costs one method call per step."""

    def wants_field(self, step: int, grid_changed: bool, sources_changed: bool) -> bool:
        return False

    def begin(self, world: Any, meta: dict[str, Any]) -> None:
        return None

    def log_step(self, rec: StepRecord) -> None:
        return None

    def end(self, result: dict[str, Any], final_events: Sequence[Event] = ()) -> None:
        return None

    def robot(self, k: int) -> NullRecorder:
        return self
