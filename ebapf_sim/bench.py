"""Benchmark sweeps: every (world, controller, seed, parameter set) once, serially, in local worker
processes or as Ray tasks, streamed to a CSV file and a JSON Lines file as the episodes finish.

The pieces, in the order a sweep uses them (the ``ebapf bench`` command is a thin shell around them):

1. :func:`suite_files` picks the world files of a suite; :func:`param_sets` expands ``--set`` and
   ``--grid`` into parameter sets; :func:`plan_tasks` validates everything and builds the
   :class:`Task` list (one task is one whole episode).
2. :func:`open_sweep` runs the tasks on a backend and yields result rows as they finish;
   :func:`run_task` is the one task function every backend runs.
3. :class:`ResultWriter` appends each row to both files (flushed and fsynced, one whole line at a
   time); :func:`resume` reloads a previous sweep's finished rows so they are not run again.

Rows: the documented episode result (:data:`~ebapf_sim.episode.RESULT_FIELDS`) plus ``params``, the
compact JSON of the overrides applied to that controller (keys sorted, values typed, ``{}`` for the
defaults), and ``error``: ``None``, or ``"ExcType: message"`` when the episode raised, in which case
the result fields are empty. A row is identified by (world, controller, seed, params).

Overrides (``--set`` and ``--grid`` keys) apply to every controller that has the parameter (and to
all of them for the simulation keys of :class:`~ebapf_sim.episode.SimParams`); a key that no selected
controller knows is an error. So a grid over an EB-APF-only parameter runs plain APF once, not once
per grid value.

Determinism: an episode depends only on its task, so the rows of a parallel or Ray sweep equal a
serial sweep's row for row (apart from ``wall_time_s``), whatever order they finish in.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import difflib
import io
import itertools
import json
import math
import multiprocessing
import os
import signal
import sys
import tempfile
from collections import deque
from collections.abc import Iterable, Iterator, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ebapf_sim.controllers import ParamError, controller_class
from ebapf_sim.episode import RESULT_FIELDS, SIM_KEYS, run_episode, split_params
from ebapf_sim.optimal import optimal_length
from ebapf_sim.stats import GroupSummary
from ebapf_sim.types import Recorder
from ebapf_sim.world import WorldSpec

ROW_FIELDS = (*RESULT_FIELDS, "params", "error")
"""Columns of a result row, in file order."""

SUITES = ("paper", "traps", "all")
"""``paper``: ``worlds/paper_*.toml``; ``traps``: every other world file except ``gen_*``; ``all``: both."""

BACKENDS = ("local", "ray")

THREAD_ENV = {name: "1" for name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
                                     "NUMEXPR_NUM_THREADS", "NUMBA_NUM_THREADS", "VECLIB_MAXIMUM_THREADS")}
"""Environment of worker processes: one thread per library, since the episodes themselves run in parallel."""


class BenchError(ValueError):
    """A bad sweep definition (world set, grid, output file). ``str()`` is one line for the user."""


# --- what to run -------------------------------------------------------------------------------------


def suite_files(suite: str, directory: Path) -> list[Path]:
    """The world files of a suite, sorted by name.

    Args:
        suite: ``paper``, ``traps`` or ``all`` (see :data:`SUITES`).
        directory: the worlds directory.

    Raises:
        BenchError: on an unknown suite, a missing directory or an empty suite.
    """
    if suite not in SUITES:
        close = difflib.get_close_matches(suite, SUITES, n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise BenchError(f"--suite {suite!r}: unknown suite{hint}; choose from {', '.join(SUITES)}")
    if not directory.is_dir():
        raise BenchError(f"{directory}: no worlds directory")
    files = sorted(directory.glob("*.toml"))
    paper = [f for f in files if f.name.startswith("paper_")]
    traps = [f for f in files if not f.name.startswith(("paper_", "gen_"))]
    chosen = {"paper": paper, "traps": traps, "all": paper + traps}[suite]
    if not chosen:
        raise BenchError(f"--suite {suite}: no world files in {directory}")
    return chosen


def param_sets(sets: Mapping[str, Any] | None, grid: Mapping[str, Sequence[Any]] | None) -> list[dict[str, Any]]:
    """The parameter sets of a sweep: ``sets`` combined with every point of the ``grid`` product.

    Args:
        sets: overrides shared by every set (``--set``).
        grid: per key, the values to sweep (``--grid k=v1,v2``); keys vary in the given order,
            the last fastest.

    Returns:
        One dict per grid point (a single ``dict(sets)`` without a grid).

    Raises:
        BenchError: when a key is both set and swept, or a grid key has no values.
    """
    sets, grid = dict(sets or {}), dict(grid or {})
    for key, values in grid.items():
        if key in sets:
            raise BenchError(f"--grid {key}: also given with --set")
        if not values:
            raise BenchError(f"--grid {key}: needs at least one value")
    return [{**sets, **dict(zip(grid, combo, strict=True))} for combo in itertools.product(*grid.values())]


def controller_keys(controller: str) -> frozenset[str]:
    """Parameter names an override may set for ``controller`` (its own and the simulation's)."""
    return frozenset(SIM_KEYS) | {f.name for f in dataclasses.fields(controller_class(controller).Params)}


def check_keys(controllers: Sequence[str], keys: Iterable[str]) -> None:
    """Raise :class:`ParamError` for a key that none of ``controllers`` (nor the simulation) knows."""
    known = frozenset().union(*(controller_keys(c) for c in controllers))
    for key in keys:
        if key not in known:
            close = difflib.get_close_matches(key, sorted(known), n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise ParamError(f"{key}: unknown parameter for controllers {', '.join(controllers)}{hint}")


def params_json(overrides: Mapping[str, Any]) -> str:
    """The canonical compact JSON of overrides (sorted keys, no spaces): a row's ``params``."""
    return json.dumps(dict(overrides), sort_keys=True, separators=(",", ":"))


def canonical_overrides(controller: str, overrides: Mapping[str, Any], world: WorldSpec | None = None
                        ) -> tuple[tuple[str, Any], ...]:
    """The overrides that apply to ``controller``, validated and typed, as sorted ``(key, value)`` pairs.

    ``kr=2`` and ``kr=2.0`` give the same pairs, hence the same row identity.

    Raises:
        ParamError: on a bad value.
    """
    mine = {k: v for k, v in overrides.items() if k in controller_keys(controller)}
    sim, ctrl = split_params(controller, mine, world)
    return tuple(sorted((k, getattr(sim if k in SIM_KEYS else ctrl, k)) for k in mine))


@dataclass(frozen=True, slots=True)
class Task:
    """One episode of a sweep (picklable: it travels to worker processes and Ray workers).

    Attributes:
        world: the world itself, so that workers need no world files.
        controller: registered controller name.
        seed: episode seed.
        overrides: canonical overrides (:func:`canonical_overrides`).
        optimal_length_m: the world's optimal path length, computed once per world.
    """

    world: WorldSpec
    controller: str
    seed: int
    overrides: tuple[tuple[str, Any], ...] = ()
    optimal_length_m: float | None = None

    @property
    def params(self) -> str:
        """The row's ``params`` column."""
        return params_json(dict(self.overrides))

    @property
    def key(self) -> tuple[str, str, int, str]:
        """(world, controller, seed, params): what identifies the task's row."""
        return self.world.name, self.controller, self.seed, self.params


def plan_tasks(worlds: Sequence[WorldSpec], controllers: Sequence[str], seeds: Sequence[int],
               sets: Sequence[Mapping[str, Any]] = ({},), *, optimal: bool = True) -> list[Task]:
    """Every (world, controller, seed, parameter set) once, validated before anything runs.

    Args:
        worlds: the worlds (names must be unique).
        controllers: registered controller names.
        seeds: episode seeds.
        sets: parameter sets (:func:`param_sets`).
        optimal: compute each world's optimal path length (once per world) for the rows.

    Returns:
        The tasks, world by world, then controller, parameter set and seed; duplicates (a grid
        over a key a controller does not have) appear once.

    Raises:
        ParamError: on an unknown controller, an unknown key or a bad value.
        BenchError: on two different worlds with the same name.
    """
    for c in controllers:
        controller_class(c)
    check_keys(controllers, {k for s in sets for k in s})
    by_name: dict[str, WorldSpec] = {}
    for w in worlds:
        if _anonymous(by_name.setdefault(w.name, w)) != _anonymous(w):
            raise BenchError(f"two different worlds are named {w.name!r} ({by_name[w.name].source}, {w.source})")
    tasks: dict[tuple[str, str, int, str], Task] = {}
    for w in by_name.values():
        opt = optimal_length(w) if optimal else None
        for c in controllers:
            for s in sets:
                overrides = canonical_overrides(c, s, w)
                for seed in seeds:
                    t = Task(w, c, int(seed), overrides, opt)
                    tasks.setdefault(t.key, t)
    return list(tasks.values())


def _anonymous(world: WorldSpec) -> WorldSpec:
    return dataclasses.replace(world, source="")


# --- running -----------------------------------------------------------------------------------------


def run_task(task: Task, recorder: Recorder | None = None) -> dict[str, Any]:
    """Run one task's episode and return its row; an exception becomes an error row.

    Args:
        task: what to run.
        recorder: an optional sink for the episode's steps (in-process runs only).

    Returns:
        The row (:data:`ROW_FIELDS`). ``KeyboardInterrupt`` is not caught.
    """
    try:
        res = run_episode(task.world, task.controller, seed=task.seed, params=dict(task.overrides),
                          recorder=recorder, compute_optimal=False)
    except Exception as exc:  # one crashing episode must not stop a sweep
        return error_row(task, exc)
    row = res.as_dict()
    row.update(controller=task.controller, optimal_length_m=task.optimal_length_m, params=task.params, error=None)
    return row


def error_row(task: Task, exc: BaseException) -> dict[str, Any]:
    """The row of a task that raised ``exc``: identity, ``optimal_length_m`` and ``error`` only."""
    row: dict[str, Any] = dict.fromkeys(ROW_FIELDS)
    message = " ".join(str(exc).split())
    row.update(world=task.world.name, controller=task.controller, seed=task.seed,
               optimal_length_m=task.optimal_length_m, params=task.params,
               error=f"{type(exc).__name__}: {message}" if message else type(exc).__name__)
    return row


@contextlib.contextmanager
def open_sweep(tasks: Sequence[Task], *, workers: int = 1, backend: str = "local",
               address: str | None = None) -> Iterator[Iterator[dict[str, Any]]]:
    """Start running ``tasks``; yield an iterator over their rows in order of completion.

    Every task is submitted on entry (worker processes are forked, or Ray started, before the
    caller starts anything else, such as a progress bar's thread). On exit, also by an exception
    or ``KeyboardInterrupt``, unfinished tasks are cancelled and the workers stopped.

    Args:
        tasks: the tasks.
        workers: parallel episodes; ``1`` runs them in this process (local backend).
        backend: ``local`` (this process or a ``ProcessPoolExecutor``) or ``ray``.
        address: Ray cluster address (``ray`` backend); ``None`` starts a local Ray instance
            with ``workers`` CPUs.

    Yields:
        The iterator of rows.
    """
    if backend not in BACKENDS:
        raise BenchError(f"--backend {backend!r}: choose from {', '.join(BACKENDS)}")
    if backend == "ray":
        with _ray_sweep(tasks, workers, address) as rows:
            yield rows
    elif workers <= 1 or len(tasks) <= 1:
        yield (run_task(t) for t in tasks)
    else:
        with _pool_sweep(tasks, min(workers, len(tasks))) as rows:
            yield rows


def _init_worker() -> None:
    """Worker-process setup: one thread per library; interrupts are the parent's business."""
    os.environ.update(THREAD_ENV)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the whole process group: the parent handles it
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # a forked copy of sigterm_as_interrupt would keep us alive


class _PoolSweep:
    """Tasks on a ``ProcessPoolExecutor`` (``fork`` on Linux), at most ``2 * workers`` in flight.

    A worker process that dies (a segfault, the OOM killer, a stray ``kill``) breaks the whole
    pool and fails every task in flight. Those tasks are then run again one at a time, each in a
    fresh single-worker pool, so that only the task that really kills its worker becomes an error
    row; the sweep goes on with a new pool.
    """

    def __init__(self, tasks: Sequence[Task], workers: int):
        self.workers = workers
        self.pending = deque(tasks)
        self._children_before = set(multiprocessing.active_children())
        self.pool = self._new_pool(workers)  # forks now, before the caller starts any thread
        self.inflight: dict[Future, Task] = {}
        self._fill()

    @staticmethod
    def _new_pool(workers: int) -> ProcessPoolExecutor:
        # fork: workers start fast and inherit the parent's registry (controllers registered at run time)
        ctx = multiprocessing.get_context("fork") if sys.platform.startswith("linux") else None
        return ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_init_worker)

    def _fill(self) -> None:
        while self.pending and len(self.inflight) < 2 * self.workers:
            t = self.pending.popleft()
            self.inflight[self.pool.submit(run_task, t)] = t

    def rows(self) -> Iterator[dict[str, Any]]:
        """Rows in order of completion."""
        while self.inflight:
            done, _ = wait(self.inflight, return_when=FIRST_COMPLETED)
            suspects = []
            for fut in done:
                task = self.inflight.pop(fut)
                try:
                    yield fut.result()
                except BrokenProcessPool:
                    suspects.append(task)
            if suspects:
                suspects += self.inflight.values()
                self.inflight.clear()
                self.pool.shutdown(wait=True)
                for task in suspects:
                    yield self._isolated(task)
                self.pool = self._new_pool(self.workers)
            self._fill()

    def _isolated(self, task: Task) -> dict[str, Any]:
        self.pool = self._new_pool(1)
        try:
            return self.pool.submit(run_task, task).result()
        except BrokenProcessPool:
            return error_row(task, RuntimeError("the worker process died while running this episode"))
        finally:
            self.pool.shutdown(wait=True)

    def stop(self) -> None:
        """Cancel what has not started and terminate the workers (3.11 has no public API for the latter)."""
        procs = list((getattr(self.pool, "_processes", None) or {}).values())  # shutdown() forgets them
        self.pool.shutdown(wait=False, cancel_futures=True)
        for proc in procs:
            with contextlib.suppress(Exception):
                proc.terminate()
        for proc in procs:
            with contextlib.suppress(Exception):
                proc.join(timeout=5)
        self.reap()

    def reap(self) -> None:
        """End any worker the pool started that is still alive (one may have been spawned late)."""
        for proc in set(multiprocessing.active_children()) - self._children_before:
            with contextlib.suppress(Exception):
                proc.terminate()
                proc.join(timeout=5)


@contextlib.contextmanager
def _pool_sweep(tasks: Sequence[Task], workers: int) -> Iterator[Iterator[dict[str, Any]]]:
    sweep = _PoolSweep(tasks, workers)
    rows = sweep.rows()
    try:
        yield rows
    except BaseException:
        rows.close()
        sweep.stop()
        raise
    finally:
        sweep.pool.shutdown(wait=True, cancel_futures=True)
        sweep.reap()


def ray_available() -> bool:
    """Whether the optional ``ray`` extra is installed."""
    import importlib.util

    return importlib.util.find_spec("ray") is not None


@contextlib.contextmanager
def _ray_sweep(tasks: Sequence[Task], workers: int, address: str | None) -> Iterator[Iterator[dict[str, Any]]]:
    import logging

    import ray

    owner = not ray.is_initialized()
    if owner:
        common = {"log_to_driver": False, "logging_level": logging.WARNING,
                  "runtime_env": {"env_vars": dict(THREAD_ENV)}}
        try:
            if address:
                ray.init(address=address, **common)
            else:
                ray.init(num_cpus=max(1, workers), include_dashboard=False, **common)
        except Exception as exc:  # a bad address, a cluster that is not there
            where = f"connect to {address}" if address else "start a local instance"
            raise BenchError(f"--backend ray: could not {where}: {' '.join(str(exc).split())}") from None
    remote = ray.remote(num_cpus=1, max_retries=1)(run_task)  # one retry if a worker dies
    refs = {remote.remote(t): t for t in tasks}
    try:
        yield _ray_completed(ray, refs)
    except BaseException:
        for ref in refs:
            with contextlib.suppress(Exception):
                ray.cancel(ref, force=True)
        raise
    finally:
        if owner:
            ray.shutdown()


def _ray_completed(ray: Any, refs: Mapping[Any, Task]) -> Iterator[dict[str, Any]]:
    pending = list(refs)
    while pending:
        done, pending = ray.wait(pending, num_returns=1)
        for ref in done:
            try:
                yield ray.get(ref)
            except Exception as exc:  # a worker died or the task was lost: an error row
                yield error_row(refs[ref], exc)


# --- result files ------------------------------------------------------------------------------------


def jsonl_path(csv_path: Path) -> Path:
    """The JSON Lines file beside a CSV result file (``results.csv`` -> ``results.jsonl``)."""
    return csv_path.with_suffix(".jsonl")


def check_out_path(csv_path: Path, *, resume: bool, force: bool) -> None:
    """Check, without writing anything, that a sweep may write ``csv_path`` and its JSON Lines file.

    Raises:
        BenchError: when a file cannot be written, or holds results that neither ``resume`` nor
            ``force`` allows to touch.
    """
    if csv_path.suffix == ".jsonl":
        raise BenchError(f"--out {csv_path}: name the .csv file; the .jsonl file is written beside it")
    for path in (csv_path, jsonl_path(csv_path)):
        if path.is_dir():
            raise BenchError(f"--out: {path} is a directory")
        parent = path.parent if str(path.parent) else Path(".")
        if not parent.is_dir():
            raise BenchError(f"--out: {parent} is not a directory")
        if not os.access(parent, os.W_OK | os.X_OK) or (path.exists() and not os.access(path, os.W_OK)):
            raise BenchError(f"--out: {path} is not writable")
        if path.exists() and path.stat().st_size and not (resume or force):
            raise BenchError(f"--out: {path} already holds results; continue it with --resume or overwrite "
                             "it with --force")


def jsonable_row(row: Mapping[str, Any]) -> dict[str, Any]:
    """A row with non-finite floats as ``None`` (JSON has no inf/NaN)."""
    return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in row.items()}


def _csv_line(values: Iterable[Any]) -> str:
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow(["" if v is None else v for v in values])
    return buf.getvalue()


class ResultWriter:
    """Streams rows to ``FILE.csv`` and ``FILE.jsonl``: each row one whole line, flushed and fsynced.

    The JSON Lines file is written first (it is what :func:`resume` reads back, with types); a
    line is formatted completely before it is written, so an interrupted sweep leaves whole rows.
    """

    def __init__(self, csv_path: Path, *, append: bool = False):
        """Open (``append``) or create/truncate both files; write the CSV header to an empty file."""
        mode = "a" if append else "w"
        self.csv_path = csv_path
        self._jsonl = jsonl_path(csv_path).open(mode, encoding="utf-8")
        self._csv = csv_path.open(mode, encoding="utf-8", newline="")
        self.rows = 0
        if self._csv.tell() == 0:
            self._put(self._csv, _csv_line(ROW_FIELDS))

    def write(self, row: Mapping[str, Any]) -> None:
        """Append one row to both files and make it durable."""
        self._put(self._jsonl, json.dumps(jsonable_row({k: row.get(k) for k in ROW_FIELDS}), allow_nan=False) + "\n")
        self._put(self._csv, _csv_line(row.get(k) for k in ROW_FIELDS))
        self.rows += 1

    @staticmethod
    def _put(f: io.TextIOBase, line: str) -> None:
        f.write(line)
        f.flush()
        os.fsync(f.fileno())

    def close(self) -> None:
        """Close both files."""
        self._jsonl.close()
        self._csv.close()

    def __enter__(self) -> ResultWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


_CSV_TYPES = {"seed": int, "steps": int, "collisions": int, "equilibria": int, "sources_injected": int,
              "sim_time_s": float, "path_length_m": float, "optimal_length_m": float, "min_clearance_m": float,
              "wall_time_s": float, "reached_goal": lambda s: s.lower() == "true"}


def _from_csv(raw: Mapping[str, str]) -> dict[str, Any]:
    row: dict[str, Any] = {}
    for k in ROW_FIELDS:
        s = raw.get(k) or ""
        row[k] = None if s == "" else _CSV_TYPES.get(k, str)(s)
    return row


def read_rows(csv_path: Path) -> list[dict[str, Any]]:
    """The rows a previous sweep wrote: from the JSON Lines file if there is one, else from the CSV.

    A last line without its newline (a sweep killed mid-write) or an unreadable line is skipped.
    """
    jl = jsonl_path(csv_path)
    if jl.exists():
        rows = []
        for line in jl.read_text(encoding="utf-8").splitlines(keepends=True):
            if not line.endswith("\n"):
                continue
            with contextlib.suppress(ValueError):
                rows.append({k: json.loads(line).get(k) for k in ROW_FIELDS})
        return rows
    if csv_path.exists():
        text = csv_path.read_text(encoding="utf-8")
        if not text.endswith("\n"):
            text = text[: text.rfind("\n") + 1]
        return [_from_csv(r) for r in csv.DictReader(io.StringIO(text))]
    return []


def row_key(row: Mapping[str, Any]) -> tuple[str, str, int, str]:
    """(world, controller, seed, params) of a row, with ``params`` in canonical form."""
    return str(row["world"]), str(row["controller"]), int(row["seed"]), params_json(json.loads(row["params"] or "{}"))


def finished_rows(csv_path: Path) -> list[dict[str, Any]]:
    """A previous sweep's finished rows (read only): their tasks need not run again.

    Error rows are left out (those episodes run again: the error may have been transient, or
    fixed since), as are partial lines and duplicates (the last row of a key wins).
    """
    return list({row_key(r): r for r in read_rows(csv_path) if not r.get("error")}.values())


def rewrite_results(csv_path: Path, rows: Sequence[Mapping[str, Any]]) -> None:
    """Atomically replace both result files with exactly ``rows`` (then append to them to resume)."""
    write_atomic(jsonl_path(csv_path), "".join(json.dumps(jsonable_row(r), allow_nan=False) + "\n" for r in rows))
    write_atomic(csv_path, _csv_line(ROW_FIELDS) + "".join(_csv_line(r.get(k) for k in ROW_FIELDS) for r in rows))


def resume(csv_path: Path) -> list[dict[str, Any]]:
    """:func:`finished_rows`, with both files rewritten to hold just those rows; returns them.

    Appending the remaining tasks' rows afterwards gives one row per task.
    """
    rows = finished_rows(csv_path)
    rewrite_results(csv_path, rows)
    return rows


def write_atomic(path: Path, text: str) -> None:
    """Write ``text`` to a temporary file beside ``path``, fsync it, then rename it over ``path``."""
    fd, tmp = tempfile.mkstemp(dir=path.parent if str(path.parent) else ".", prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def comparable(row: Mapping[str, Any]) -> dict[str, Any]:
    """A row without its wall time: what must agree between serial, parallel and Ray runs."""
    return {k: v for k, v in row.items() if k != "wall_time_s"}


# --- plot --------------------------------------------------------------------------------------------


def plot_available() -> bool:
    """Whether the optional ``plot`` extra (matplotlib) is installed."""
    import importlib.util

    return importlib.util.find_spec("matplotlib") is not None


def plot_summary(summaries: Sequence[GroupSummary], path: Path) -> None:
    """Draw success rate (with its 95 % Wilson interval) and median path ratio per world and controller.

    Grouped bars: one group per world, one bar per controller (and parameter set). Uses
    matplotlib's object API only (no pyplot state, no display needed).
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    worlds = list(dict.fromkeys(s.world for s in summaries))
    series = list(dict.fromkeys(_series_label(s) for s in summaries))
    width = 0.8 / max(1, len(series))
    fig = Figure(figsize=(max(6.0, 1.6 * len(worlds) * max(1, len(series)) ** 0.5), 7.0), layout="constrained")
    FigureCanvasAgg(fig)
    ax_ok, ax_ratio = fig.subplots(2, 1, sharex=True)
    for j, label in enumerate(series):
        xs, rate, err_lo, err_hi, ratio = [], [], [], [], []
        for i, w in enumerate(worlds):
            s = next((s for s in summaries if s.world == w and _series_label(s) == label), None)
            if s is None:
                continue
            xs.append(i - 0.4 + width * (j + 0.5))
            r = s.success_rate if s.success_rate is not None else math.nan
            rate.append(r)
            err_lo.append(max(0.0, r - s.ci_low) if math.isfinite(r) else 0.0)
            err_hi.append(max(0.0, s.ci_high - r) if math.isfinite(r) else 0.0)
            ratio.append(s.median_ratio if s.median_ratio is not None else math.nan)
        ax_ok.bar(xs, rate, width, yerr=[err_lo, err_hi], capsize=3, label=label)
        ax_ratio.bar(xs, ratio, width, label=label)
    ax_ok.set_ylabel("success rate (95 % Wilson)")
    ax_ok.set_ylim(0.0, 1.05)
    ax_ok.legend(fontsize="small")
    ax_ratio.set_ylabel("median path / optimal (successes)")
    ax_ratio.axhline(1.0, color="grey", linewidth=0.8)
    ax_ratio.set_xticks(range(len(worlds)), worlds, rotation=20, ha="right")
    fig.savefig(path, dpi=120)


def _series_label(s: GroupSummary) -> str:
    return s.controller if s.params == "{}" else f"{s.controller} {s.params}"
