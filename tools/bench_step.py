"""Per-step cost of the simulation loop, and its breakdown (not a test: prints figures).

Runs the real episode loop (``run_episode``) on a 20 m x 20 m world with about 50 obstacles
(36 rays, 0.1 m cells, no recording) and on a 100 m x 100 m world of the same obstacle density
(1000 x 1000 cells). The per-step time is the median of the intervals between consecutive steps;
the breakdown comes from the episode's own phase timer (``Episode(timer=PhaseTimer())``: physics =
pymunk stepping + clearance query, sensing = ray cast, mapping = grid integration, control = the
controller) with the field at the robot timed by a subclass of the controller (control = the
controller minus the field).
``full_field_us`` is one recomputation of the whole field image (display only, never per step).

    python tools/bench_step.py [--json] [--steps N] [--repeats K] [--record] [--record-only] [--record-parts]
                               [--record-split] [--rays N]
    python tools/bench_step.py --world FILE.toml [--controllers apf,ebapf,ebapf_plus] [--steps N]

``--world`` measures the given world instead (mean / median / p99 step per controller, and the
breakdown), e.g. an imported real map.

With ``--record`` it also runs the 20 m episode recorded to a temporary .rrd and reports
``record_ratio`` = recorded / unrecorded wall time of the same episode (each recorded run right after
an unrecorded one; the median of ``--repeats`` pairs) and ``record_us_per_step``, what the recording adds
to a step (the difference of the two wall times over the steps, median). ``--record-only`` measures
just these (and the file's size), not the step figures. ``--record-parts`` (with either) adds where the
recorded episode's extra time goes (``record_parts_us``, us per step of the episode, median of
``--repeats`` pairs): ``begin`` (opening the recording), ``images`` (the controller computing the
field images), ``steps`` (the episode's recording work of each step: the step record, buffering, keeping
images, events and sources), ``batches`` (handing the batches over to the writer, also the last one
from ``end``), ``end`` (the final events and pose, the result), ``wait`` (waiting for the writer to finish
the file after the last hand-over), and ``other``, the rest of the difference to the unrecorded episode (the
step itself slowed down by the recording's work between its phases, and by the writer on the other core).
The figures are the recorded run's after a first one that started the writer process;
``record_first_extra_s`` is what that first one added, start-up included. ``writer_cpu_us_per_step`` is the
writer process's CPU time per step (its work, beside the episode's). ``--writer inline`` measures the
recording written in the episode's own process (``EBAPF_RECORD_WRITER=inline``). ``--record-split`` (with
either) splits the recorded episode's extra wall time another way, by leaving parts out (``record_split_ms``, ms an
episode): ``episode``, the recorder writing into a channel that drops every message (the episode's own recording
work); ``hand_over``, what pickling each message for the writer process adds; ``writer``, what the real writer
process adds to that (the transport, its work on the other core as it slows the episode, the wait for the file at
the end); ``end_wait``, the recorder's ``end`` alone (the final hand-over and the wait for the finished file).

Every report carries ``machine``: the 1-minute load average when it started and ``python_loop_ms``, the time of a
fixed pure-Python loop (200,000 additions, the fastest of 5), which moves with the machine's speed as the step does
(figures of different days are comparable only through such a figure, or a before/after pair run in turn);
``record_ratio_range`` is the lowest and highest of the pairs behind ``record_ratio``.

With ``--first-run`` it reports what a new process pays before its first step (``first_run``, s):
importing numba, importing the package's step modules, the compiled kernels' first call when they
must be compiled (an empty ``NUMBA_CACHE_DIR``) and when they load from that on-disk cache, each in
a fresh interpreter (median of ``--repeats``); ``image_kernels_*`` the same for the field image's kernels
(a recorded run's first images) and ``capture_kernel_*`` for the recording's per-step capture.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from _args import ArgumentParser, controllers, existing_file, int_in, one_line, positive_int

from ebapf_sim.controllers import controller_class, make_params
from ebapf_sim.episode import PhaseTimer, run_episode
from ebapf_sim.recording import channel as channel_mod
from ebapf_sim.world import WorldError, WorldSpec, load_world, world_from_dict

PARTS = ("physics", "sensing", "mapping", "field", "control")


def machine_state() -> dict[str, float]:
    """The machine as the report starts: its 1-minute load average, and the fastest of 5 runs of a fixed
    pure-Python loop (ms; see the module's doc)."""
    def loop() -> float:
        t0 = time.perf_counter()
        total = 0
        for i in range(200_000):
            total += i
        return (time.perf_counter() - t0) * 1e3

    return {"load_avg_1m": round(os.getloadavg()[0], 2), "python_loop_ms": round(min(loop() for _ in range(5)), 2)}


def clutter_world(size: float, n_obstacles: int, seed: int = 11, rays: int = 36) -> WorldSpec:
    """A square world with ``n_obstacles`` random discs and convex polygons, start and goal in opposite corners."""
    rng = np.random.default_rng(seed)
    start, goal = (1.05, 1.05), (size - 1.05, size - 1.05)
    obstacles, centres = [], []
    tries = 0
    while len(obstacles) < n_obstacles and tries < 100 * n_obstacles:
        tries += 1
        c = rng.uniform(2.0, size - 2.0, 2)
        r = rng.uniform(0.3, 0.8)
        if min(math.dist(c, start), math.dist(c, goal)) < r + 1.5:
            continue
        if any(math.dist(c, o) < r + ro + 0.9 for o, ro in centres):
            continue
        centres.append((c, r))
        if rng.random() < 0.5:
            obstacles.append({"circle": {"center": c.tolist(), "radius": float(r)}})
        else:
            k = int(rng.integers(3, 7))
            a = rng.uniform(0, 2 * math.pi) + np.arange(k) * 2 * math.pi / k
            obstacles.append({"polygon": np.column_stack([c[0] + r * np.cos(a), c[1] + r * np.sin(a)]).tolist()})
    data = {"name": f"bench-{size:g}m", "bounds": [0.0, 0.0, size, size], "robot": {"start": list(start)},
            "goal": {"position": list(goal)}, "sensor": {"rays": rays, "range": 3.0}, "obstacles": obstacles}
    try:
        return world_from_dict(data)
    except WorldError as exc:  # pragma: no cover - the draw above keeps clear of start and goal
        raise SystemExit(f"could not build the benchmark world: {exc}") from None


def timed_controller(name: str, timer: PhaseTimer):
    """The named controller, with the field evaluation at the robot (``sample``) charged to ``timer``."""
    base = controller_class(name)
    pc = time.perf_counter

    class Timed(base):  # a subclass: the library carries no timing code of its own
        def sample(self, obs):
            t0 = pc()
            s = super().sample(obs)
            timer.add("field", pc() - t0)
            return s

    return Timed(make_params(name))


def run_timed(world: WorldSpec, steps: int, controller: str = "ebapf", recorder=None):
    """Run one episode; return (per-step interval median us, wall time of the whole call (s), result)."""
    stamps: list[float] = []
    t0 = time.perf_counter()
    res = run_episode(world, controller, seed=0, max_steps=steps, recorder=recorder,
                      on_step=lambda _s: stamps.append(time.perf_counter()))
    wall = time.perf_counter() - t0  # the whole call: recorder start-up and finalisation included
    dts = np.diff(np.asarray(stamps)) * 1e6
    return float(np.median(dts)) if dts.size else float("nan"), wall, res


def step_stats(world: WorldSpec, steps: int, controller: str) -> dict[str, float]:
    """Mean, median and 99th-percentile step interval (us) of one unrecorded episode."""
    stamps: list[float] = []
    res = run_episode(world, controller, seed=0, max_steps=steps, on_step=lambda _s: stamps.append(time.perf_counter()))
    dts = np.diff(np.asarray(stamps)) * 1e6
    return {"mean_us": round(float(dts.mean()), 1), "median_us": round(float(np.median(dts)), 1),
            "p99_us": round(float(np.percentile(dts, 99)), 1), "max_us": round(float(dts.max()), 1),
            "steps": res.steps, "outcome": res.outcome}


def breakdown(world: WorldSpec, steps: int, controller: str = "ebapf") -> dict[str, float]:
    """Per-step cost of each phase (us): the episode's own phase timer, and the field inside the controller."""
    timer = PhaseTimer()
    timer.seconds["field"] = 0.0
    res = run_episode(world, timed_controller(controller, timer), seed=0, max_steps=steps, timer=timer)
    n = max(res.steps, 1)
    t = timer.seconds
    parts = {"physics": t["physics"], "sensing": t["sensing"], "mapping": t["mapping"], "field": t["field"],
             "control": max(0.0, t["control"] - t["field"])}
    return {k: v / n * 1e6 for k, v in parts.items()}


def full_field_us(world: WorldSpec, steps: int, repeats: int = 5) -> float:
    """Cost of one whole field image on the grid an episode has built."""
    from ebapf_sim.controllers import make_controller

    ctrl = make_controller("ebapf")
    seen: dict[str, object] = {}

    class Keep:
        def wants_field(self, step, grid_changed, sources_changed):
            return False

        def begin(self, world, meta):
            pass

        def log_step(self, rec):
            seen["grid"] = rec.grid

        def end(self, result, events):
            pass

    run_episode(world, ctrl, seed=0, max_steps=steps, recorder=Keep())
    grid = seen["grid"]
    goal = np.array(world.goal.position)
    times = []
    for _ in range(repeats):
        fresh = ctrl._make_field(ctrl.task)  # no cached parts: the whole recomputation
        t0 = time.perf_counter()
        fresh.image(grid, goal, ())
        times.append(time.perf_counter() - t0)
    return statistics.median(times) * 1e6


def record_parts(world: WorldSpec, steps: int, repeats: int) -> dict[str, float]:
    """Where a recorded episode's extra time goes in the episode's process (us per step; see the module's doc),
    each recorded run right after an unrecorded one. Subclasses time the recorder's ``begin``, ``end`` and
    hand-overs and the controller's ``field_image``, the episode's ``_record`` and the channel's ``close`` (the
    wait for the writer) are wrapped for the run: the library carries no timing code. Each part is its own
    time (a hand-over from ``end`` counts as ``batches``, the wait in ``end`` as ``wait``)."""
    from ebapf_sim.episode import Episode
    from ebapf_sim.recording import RerunRecorder
    from ebapf_sim.recording import channel as ch

    acc: dict[str, float] = {}
    inner = [0.0]  # time spent in timed calls below the current one
    pc = time.perf_counter

    def timed(name, fn):
        def run(*args, **kwargs):
            outer, inner[0] = inner[0], 0.0
            t0 = pc()
            try:
                return fn(*args, **kwargs)
            finally:
                took = pc() - t0
                acc[name] = acc.get(name, 0.0) + took - inner[0]
                inner[0] = outer + took
        return run

    class Timed(RerunRecorder):
        begin = timed("begin", RerunRecorder.begin)
        end = timed("end", RerunRecorder.end)
        _flush = timed("batches", RerunRecorder._flush)

    base = controller_class("ebapf")

    class TimedController(base):
        field_image = timed("images", base.field_image)

    original, close = Episode._record, ch._Channel.close
    parts: dict[str, list[float]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        run_timed(world, steps, recorder=RerunRecorder(Path(tmp) / "warm.rrd"))  # the writer has started
        Episode._record = timed("steps", original)
        ch._Channel.close = timed("wait", close)
        try:
            for k in range(repeats):
                plain = run_timed(world, steps)[1]
                acc.clear()
                t0 = pc()
                res = run_episode(world, TimedController(make_params("ebapf")), seed=0, max_steps=steps,
                                  recorder=Timed(Path(tmp) / f"parts{k}.rrd"))
                acc["other"] = pc() - t0 - plain - sum(acc.values())
                for name, seconds in acc.items():
                    parts.setdefault(name, []).append(seconds / max(res.steps, 1) * 1e6)
        finally:
            Episode._record, ch._Channel.close = original, close
    names = ("begin", "images", "steps", "batches", "end", "wait", "other")
    return {name: round(statistics.median(parts.get(name, [0.0])), 1) for name in names}


class _Dropping(channel_mod._Channel):
    """A channel that takes every message and writes nothing (``record_split``): to the recorder, a writer that is
    done at once. With ``pickled`` each message is first pickled as for the writer process."""

    def __init__(self, pickled: bool):
        super().__init__()
        self.pickled = pickled

    def _put(self, method: str, args: tuple) -> None:
        if self.pickled:
            channel_mod.pickled(method, args)
        if method == "close":
            self.replies.put("closed", args[0], None)


def record_split(world: WorldSpec, steps: int, repeats: int) -> dict[str, float]:
    """Where the recorded episode's extra wall time goes, found by leaving parts out (ms an episode, each the
    median of ``repeats`` recorded runs, each right after an unrecorded one, the variants in turn):

    - ``episode``: the recorder with a channel that drops every message: the episode's own recording work (the
      step records, the buffering, the field images, the batches' assembly, the recorder's begin and end);
    - ``hand_over``: the same with every message pickled as for the writer process, minus ``episode``;
    - ``writer``: the real writer process, minus both: the messages' transport, the writer's work on the other
      core as it slows the episode, and the wait for the file to be finished at the end (``end_wait``, measured
      alone: the recorder's ``end`` with the real writer).
    Only for the writer process (``EBAPF_RECORD_WRITER`` unset or ``process``)."""
    from ebapf_sim.recording import RerunRecorder

    real = channel_mod.channel()
    if not isinstance(real, channel_mod.ProcessChannel):
        raise SystemExit("--record-split: only for the writer process (EBAPF_RECORD_WRITER=process)")
    variants = {"dropped": _Dropping(False), "pickled": _Dropping(True), "writer": real}
    extra: dict[str, list[float]] = {v: [] for v in variants}
    ends: list[float] = []

    class EndTimed(RerunRecorder):  # the recorder's end, with the real writer
        def end(self, *args, **kwargs):
            t0 = time.perf_counter()
            try:
                return super().end(*args, **kwargs)
            finally:
                if self._channel is real:
                    ends.append(time.perf_counter() - t0)

    with tempfile.TemporaryDirectory() as tmp:
        try:
            for k in range(repeats):
                for name in (variants if k % 2 == 0 else list(variants)[::-1]):
                    channel_mod._current["process"] = variants[name]  # the channel the next recorder takes
                    plain = run_timed(world, steps)[1]
                    rec = run_timed(world, steps, recorder=EndTimed(Path(tmp) / f"split{k}.rrd"))[1]
                    extra[name].append((rec - plain) * 1e3)
        finally:
            channel_mod._current["process"] = real
    med = {name: statistics.median(v) for name, v in extra.items()}
    return {"episode": round(med["dropped"], 1), "hand_over": round(med["pickled"] - med["dropped"], 1),
            "writer": round(med["writer"] - med["pickled"], 1), "end_wait": round(statistics.median(ends) * 1e3, 1),
            "total": round(med["writer"], 1)}


def _cpu_s(pid: int) -> float:
    """User + system CPU time (s) of a process so far (Linux; NaN elsewhere)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return math.nan
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def record_cost(world: WorldSpec, steps: int, repeats: int) -> dict[str, float]:
    """Recorded / unrecorded wall time of the same episode (whole call, file finalised), in pairs run in turn,
    after a first recorded run that starts the writer (its extra time is ``record_first_extra_s``); and the
    writer process's CPU time per step (``writer_cpu_us_per_step``, ``null`` for the inline writer)."""
    from ebapf_sim.recording import RerunRecorder
    from ebapf_sim.recording import channel as ch

    ratios, extra, sizes, cpu = [], [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        plain = run_timed(world, steps)[1]
        first = run_timed(world, steps, recorder=RerunRecorder(Path(tmp) / "first.rrd"))[1]
        writer = ch.channel()
        pid = writer.proc.pid if isinstance(writer, ch.ProcessChannel) else None
        for k in range(repeats):
            plain = run_timed(world, steps)[1]
            path = Path(tmp) / f"bench{k}.rrd"
            c0 = _cpu_s(pid) if pid else math.nan
            rec, res = run_timed(world, steps, recorder=RerunRecorder(path))[1:]
            if pid:
                cpu.append((_cpu_s(pid) - c0) / max(res.steps, 1) * 1e6)
            ratios.append(rec / plain)
            extra.append((rec - plain) / max(res.steps, 1) * 1e6)
            sizes.append(path.stat().st_size)
    return {"record_ratio": round(statistics.median(ratios), 3),
            "record_ratio_range": [round(min(ratios), 3), round(max(ratios), 3)],
            "record_us_per_step": round(statistics.median(extra), 1),
            "record_mb": round(statistics.median(sizes) / 1e6, 2),
            "record_first_extra_s": round(first - plain, 3),
            "writer": "process" if pid else "inline",
            "writer_cpu_us_per_step": round(statistics.median(cpu), 1) if cpu else None}


_FIRST_RUN = """
import json, time
t0 = time.perf_counter()
import numba
t1 = time.perf_counter()
import numpy as np
from ebapf_sim.episode import Episode
from ebapf_sim.grid import OccupancyGrid
from ebapf_sim.sensors import RangeSensor
t2 = time.perf_counter()
edges = np.array([[[0.0, 0.0], [4.0, 0.0]], [[4.0, 0.0], [4.0, 4.0]]])
sen = RangeSensor(rays=8, range_m=3.0, fov_deg=360.0, noise_std_m=0.0, edges=edges, bounds=(0.0, 0.0, 4.0, 4.0))
grid = OccupancyGrid((0.0, 0.0, 4.0, 4.0), 0.1)
grid.integrate(sen.scan(np.array([2.0, 2.0]), 0.0))
grid.nearest(2.0, 2.0, 1.0)
t3 = time.perf_counter()
from ebapf_sim.field import FieldParams, PotentialField  # the recording's field image: its kernels
from ebapf_sim.types import VirtualSource
field = PotentialField(FieldParams(), robot_radius_m=0.2)
field.image(grid, np.array([3.5, 3.5]))
grid.mark_points(np.array([[1.0, 1.0]]))  # a map that gains cells, and a source
source = VirtualSource(ident=0, position=(2.0, 1.0), spawn_point=(2.0, 2.0), radius_m=1.0, gain=5.0, influence_m=2.5,
                       born_step=0)
field.image(grid, np.array([3.5, 3.5]), (source,))
t4 = time.perf_counter()
from ebapf_sim.recording.capture import put_step  # a recording's per-step capture (with the episode's types)
rows, ends, hits = np.empty((2, 16)), np.empty((1, 8, 2), np.float32), np.empty((1, 8), bool)
v = np.zeros(2)
scan = sen.scan(np.array([2.0, 2.0]), 0.0)
put_step(rows, ends, hits, 0, 0, 0.0, v, v, v, v, v, 1.0, v, 1.0, scan.points, scan.hit)
t5 = time.perf_counter()
print(json.dumps({"import_numba_s": t1 - t0, "import_step_modules_s": t2 - t1, "first_kernel_calls_s": t3 - t2,
                  "first_images_s": t4 - t3, "first_capture_s": t5 - t4}))
"""


def first_run(repeats: int) -> dict[str, float]:
    """Import and kernel start-up costs of a fresh interpreter: compiling (empty cache) and loading the cache."""
    out: dict[str, list[float]] = {}
    env = dict(os.environ)
    root = str(Path(__file__).resolve().parent.parent)
    env["PYTHONPATH"] = root + os.pathsep + env.get("PYTHONPATH", "")
    for _ in range(repeats):
        with tempfile.TemporaryDirectory() as cache:
            env["NUMBA_CACHE_DIR"] = cache
            for label in ("compile", "cached"):
                t0 = time.perf_counter()
                res = subprocess.run([sys.executable, "-c", _FIRST_RUN], env=env, capture_output=True, text=True,
                                     check=True)
                total = time.perf_counter() - t0
                got = json.loads(res.stdout)
                if label == "compile":
                    out.setdefault("import_numba_s", []).append(got["import_numba_s"])
                    out.setdefault("import_step_modules_s", []).append(got["import_step_modules_s"])
                out.setdefault(f"kernels_{label}_s", []).append(got["first_kernel_calls_s"])
                out.setdefault(f"image_kernels_{label}_s", []).append(got["first_images_s"])
                out.setdefault(f"capture_kernel_{label}_s", []).append(got["first_capture_s"])
                out.setdefault(f"process_{label}_s", []).append(total)
    return {k: round(statistics.median(v), 3) for k, v in out.items()}


def main() -> None:
    ap = ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--steps", type=int_in(1, 10_000_000), default=3000, help="control steps per episode")
    ap.add_argument("--repeats", type=positive_int, default=3, help="episodes per figure (median)")
    ap.add_argument("--record", action="store_true", help="also measure the recorded/unrecorded wall-time ratio")
    ap.add_argument("--record-only", action="store_true", help="measure only the recording's cost")
    ap.add_argument("--record-parts", action="store_true",
                    help="with --record(-only), an error without: where its time goes")
    ap.add_argument("--record-split", action="store_true", help="with --record(-only), an error without: its extra "
                    "time split into the episode's, the hand-over's, the writer's")
    ap.add_argument("--writer", choices=("process", "inline"), default=None,
                    help="where recordings are written (default: EBAPF_RECORD_WRITER, else the writer process)")
    ap.add_argument("--rays", type=int_in(1, 2048), default=36, help="beams of the bench worlds' sensor")
    ap.add_argument("--first-run", action="store_true", help="also measure import, compile and cache-load costs")
    ap.add_argument("--world", type=existing_file, help="measure this world file instead of the bench worlds")
    ap.add_argument("--controllers", type=controllers, default="apf,ebapf,ebapf_plus",
                    help="with --world: controllers to time")
    args = ap.parse_args()
    for flag in ("record_parts", "record_split"):
        if getattr(args, flag) and not (args.record or args.record_only):
            ap.error(f"--{flag.replace('_', '-')}: only with --record or --record-only")
    if args.writer:
        os.environ["EBAPF_RECORD_WRITER"] = args.writer
    if args.record_split and os.environ.get(channel_mod.WRITER_ENV) == "inline":
        ap.error("--record-split: only for the writer process (EBAPF_RECORD_WRITER=process)")
    with one_line(ap):
        if args.world is not None:
            world_report(args)
        else:
            bench_report(args)


def bench_report(args: argparse.Namespace) -> None:
    machine = machine_state()
    small = clutter_world(20.0, 50, rays=args.rays)
    run_timed(small, 200)  # warm-up (imports, caches)
    if args.record_only:
        out = {"steps": args.steps, "rays": args.rays, **record_cost(small, args.steps, args.repeats),
               "machine": machine}
        if args.record_parts:
            out["record_parts_us"] = record_parts(small, args.steps, args.repeats)
        if args.record_split:
            out["record_split_ms"] = record_split(small, args.steps, args.repeats)
        print(json.dumps(out) if args.json else
              f"recording: recorded/unrecorded wall time {out['record_ratio']:.2f} "
              f"({out['record_ratio_range'][0]:.2f}-{out['record_ratio_range'][1]:.2f}; "
              f"+{out['record_us_per_step']:.0f} us a step), file {out['record_mb']:.1f} MB"
              + (", per step: " + ", ".join(f"{k} {v:.1f}" for k, v in out["record_parts_us"].items())
                 if args.record_parts else "")
              + (", ms an episode: " + ", ".join(f"{k} {v:.1f}" for k, v in out["record_split_ms"].items())
                 if args.record_split else "") + "\n" + _machine_line(machine))
        return
    big = clutter_world(100.0, 1250, rays=args.rays)
    small_runs = [run_timed(small, args.steps) for _ in range(args.repeats)]
    big_runs = [run_timed(big, args.steps) for _ in range(args.repeats)]
    step_us = statistics.median(r[0] for r in small_runs)
    big_us = statistics.median(r[0] for r in big_runs)
    parts = breakdown(small, args.steps)
    big_parts = breakdown(big, args.steps)
    out = {
        "step_us": round(step_us, 1),
        "big_world_step_us": round(big_us, 1),
        "big_over_small": round(big_us / step_us, 3),
        "full_field_us": round(full_field_us(small, args.steps), 1),
        "big_full_field_us": round(full_field_us(big, args.steps, repeats=2), 1),
        "parts_us": {k: round(v, 1) for k, v in parts.items()},
        "big_parts_us": {k: round(v, 1) for k, v in big_parts.items()},
        "steps": args.steps,
        "rays": args.rays,
        "small_world": {"obstacles": len(small.obstacles), "edges": int(small.edges().shape[0]), "cells": 200 * 200,
                        "episode_steps": small_runs[0][2].steps},
        "big_world": {"obstacles": len(big.obstacles), "edges": int(big.edges().shape[0]), "cells": 1000 * 1000,
                      "episode_steps": big_runs[0][2].steps},
        "machine": machine,
    }
    if args.record:
        out.update(record_cost(small, args.steps, args.repeats))
        if args.record_parts:
            out["record_parts_us"] = record_parts(small, args.steps, args.repeats)
        if args.record_split:
            out["record_split_ms"] = record_split(small, args.steps, args.repeats)
    if args.first_run:
        out["first_run"] = first_run(args.repeats)
    if args.json:
        print(json.dumps(out))
        return
    sw = out["small_world"]
    print(f"20 m world ({sw['obstacles']} obstacles, {sw['edges']} edges, 200x200 cells, {args.rays} rays)")
    print(f"  median step: {out['step_us']:.1f} us")
    for k in PARTS:
        print(f"    {k:8s} {out['parts_us'][k]:7.1f} us")
    print(f"  whole field image once: {out['full_field_us']:.0f} us")
    print(f"100 m world ({out['big_world']['obstacles']} obstacles, 1000x1000 cells)")
    print(f"  median step: {out['big_world_step_us']:.1f} us  ({out['big_over_small']:.2f} x the 20 m world)")
    for k in PARTS:
        print(f"    {k:8s} {out['big_parts_us'][k]:7.1f} us")
    print(f"  whole field image once: {out['big_full_field_us']:.0f} us")
    if args.record:
        lo, hi = out["record_ratio_range"]
        print(f"recording: recorded/unrecorded wall time {out['record_ratio']:.2f} ({lo:.2f}-{hi:.2f}), "
              f"file {out['record_mb']:.1f} MB")
    if args.first_run:
        print("first run (s): " + ", ".join(f"{k} {v:.3f}" for k, v in out["first_run"].items()))
    print(_machine_line(machine))


def _machine_line(machine: dict[str, float]) -> str:
    return (f"machine: load average {machine['load_avg_1m']:.2f} at the start, "
            f"a fixed Python loop {machine['python_loop_ms']:.1f} ms")


def world_report(args: argparse.Namespace) -> None:
    world = load_world(args.world)
    machine = machine_state()
    run_timed(world, 100)  # warm-up
    out: dict[str, object] = {"world": world.name, "edges": int(world.edges().shape[0]), "steps": args.steps,
                              "size_m": [world.width, world.height], "machine": machine}
    for name in args.controllers:
        stats = step_stats(world, args.steps, name)
        stats["parts_us"] = {k: round(v, 1) for k, v in breakdown(world, args.steps, name).items()}
        out[name] = stats
    if args.json:
        print(json.dumps(out))
        return
    print(f"{world.name}: {world.width:g} x {world.height:g} m, {out['edges']} edges, {args.steps} steps")
    for name in args.controllers:
        st = out[name]
        parts = "  ".join(f"{k} {v:.0f}" for k, v in st["parts_us"].items())
        print(f"  {name:12s} mean {st['mean_us']:7.1f}  median {st['median_us']:7.1f}  p99 {st['p99_us']:8.1f}  "
              f"max {st['max_us']:8.0f} us   ({parts})")
    print(_machine_line(machine))


if __name__ == "__main__":
    main()
