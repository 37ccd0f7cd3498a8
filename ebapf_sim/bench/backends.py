"""Running tasks: :func:`run_task` (the one task function every backend runs), in this process,
on local worker processes or as Ray tasks.

Determinism: an episode depends only on its task, so the rows of a parallel or Ray sweep equal a
serial sweep's row for row (apart from ``wall_time_s``), whatever order they finish in.
"""

from __future__ import annotations

import contextlib
import ctypes
import importlib.util
import multiprocessing
import os
import re
import signal
import socket
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from ebapf_sim.bench.plan import ROW_FIELDS, BenchError, Task
from ebapf_sim.episode import run_episode
from ebapf_sim.types import Recorder

BACKENDS = ("local", "ray")

THREAD_ENV = {name: "1" for name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
                                     "NUMEXPR_NUM_THREADS", "NUMBA_NUM_THREADS", "VECLIB_MAXIMUM_THREADS")}
"""Environment of worker processes: one thread per library, since the episodes themselves run in parallel."""


def run_task(task: Task, recorder: Recorder | None = None) -> list[dict[str, Any]]:
    """Run one task's episode and return its rows, one per robot; an exception becomes one error row.

    Args:
        task: what to run.
        recorder: an optional sink for the episode's steps (in-process runs only).

    Returns:
        The rows (:data:`~ebapf_sim.bench.plan.ROW_FIELDS`), by robot. A row's ``controller`` is the
        task's (the sweep's), even for a robot whose world names its own. ``KeyboardInterrupt`` is
        not caught.
    """
    try:
        res = run_episode(task.world, task.controller, seed=task.seed, params=dict(task.overrides),
                          recorder=recorder)
    except Exception as exc:  # one crashing episode must not stop a sweep
        return [error_row(task, exc)]
    rows = []
    for r in res.rows():
        row = r.as_dict()
        row.update(controller=task.controller, optimal_length_m=task.optimal_for(r.robot or 0), params=task.params,
                   error=None)
        rows.append(row)
    return rows


def error_row(task: Task, exc: BaseException) -> dict[str, Any]:
    """The row of a task that raised ``exc``: identity, ``optimal_length_m`` and ``error`` only."""
    row: dict[str, Any] = dict.fromkeys(ROW_FIELDS)
    message = " ".join(str(exc).split())
    row.update(world=task.world.name, controller=task.controller, seed=task.seed,
               optimal_length_m=task.optimal_length_m, params=task.params,
               error=f"{type(exc).__name__}: {message}" if message else type(exc).__name__)
    return row


def run_serial(tasks: Sequence[Task], *, recorder_for: Callable[[Task], Recorder | None] | None = None,
               on_row: Callable[[dict[str, Any]], None] | None = None) -> list[dict[str, Any]]:
    """Run ``tasks`` one after the other in this process, in order; their rows.

    Args:
        tasks: the tasks.
        recorder_for: the recorder of a task's episode (``None``: not recorded).
        on_row: called with each row as it is finished.
    """
    rows = []
    for t in tasks:
        for row in run_task(t, recorder_for(t) if recorder_for is not None else None):
            rows.append(row)
            if on_row is not None:
                on_row(row)
    return rows


def ray_available() -> bool:
    """Whether the optional ``ray`` extra is installed."""
    return importlib.util.find_spec("ray") is not None


def check_backend(backend: str, address: str | None = None) -> None:
    """Check a backend choice without starting it.

    Raises:
        BenchError: on an unknown backend, an address without Ray, or Ray not installed.
    """
    if backend not in BACKENDS:
        raise BenchError(f"--backend {backend!r}: choose from {', '.join(BACKENDS)}")
    if address is not None and backend != "ray":
        raise BenchError("--address: only with --backend ray")
    if backend == "ray" and not ray_available():
        raise BenchError("--backend ray needs Ray: pip install 'ebapf_sim[ray]'")
    if backend == "ray" and address is not None:
        _check_reachable(address)


RAY_CONNECT_TIMEOUT_S = 5.0
"""How long ``--address HOST:PORT`` may take to accept a connection before the sweep is refused."""


def _check_reachable(address: str) -> None:
    """Refuse at once a cluster address nobody answers at (``ray.init`` would retry for a minute or more,
    with Ray's own warnings); ``auto``, ``local`` and what is not ``[ray://]HOST:PORT`` are left to Ray."""
    m = re.fullmatch(r"(?:ray://)?\[?([^\[\]/]+?)\]?:(\d{1,5})", address.strip())
    if m is None:
        if address.strip() in ("auto", "local"):
            return
        raise BenchError(f"--address {address!r}: expected HOST:PORT, ray://HOST:PORT, auto or local")
    host, port = m.group(1), int(m.group(2))
    try:
        socket.create_connection((host, port), timeout=RAY_CONNECT_TIMEOUT_S).close()
    except OSError as exc:
        why = "timed out" if isinstance(exc, TimeoutError) else (exc.strerror or str(exc))
        raise BenchError(f"--address {address}: no Ray cluster answers there ({why})") from None


@contextlib.contextmanager
def open_sweep(tasks: Sequence[Task], *, workers: int = 1, backend: str = "local",
               address: str | None = None) -> Iterator[Iterator[list[dict[str, Any]]]]:
    """Start running ``tasks``; yield an iterator over their rows (a list per task, one row per robot)
    in order of completion.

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

    Raises:
        BenchError: on a bad backend choice (:func:`check_backend`) or a Ray that cannot start.
    """
    check_backend(backend, address)
    if backend == "ray":
        with _ray_sweep(tasks, workers, address) as rows:
            yield rows
    elif workers <= 1 or len(tasks) <= 1:
        yield (run_task(t) for t in tasks)
    else:
        with _pool_sweep(tasks, min(workers, len(tasks))) as rows:
            yield rows


def _init_worker(parent: int | None = None) -> None:
    """Worker-process setup: one thread per library; interrupts are the parent's business; die with the parent."""
    os.environ.update(THREAD_ENV)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the whole process group: the parent handles it
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # a forked copy of sigterm_as_interrupt would keep us alive
    if parent is not None:
        die_with_parent(parent)


_PR_SET_PDEATHSIG = 1


def die_with_parent(parent: int) -> None:
    """Make this process end when its parent ``parent`` does (even by SIGKILL, which no handler sees).

    On Linux the kernel sends SIGKILL at the parent's death (``prctl(PR_SET_PDEATHSIG)``); elsewhere
    a daemon thread checks every second whether the parent is still the one that started us. A
    parent already gone by now ends this process at once.
    """
    armed = False
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            armed = libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) == 0
        except (OSError, AttributeError):
            armed = False
    if os.getppid() != parent:  # the parent died before the request took effect
        os._exit(1)
    if not armed:
        threading.Thread(target=_watch_parent, args=(parent,), name="watch-parent", daemon=True).start()


def _watch_parent(parent: int) -> None:
    while os.getppid() == parent:
        time.sleep(1.0)
    os._exit(1)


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
        return ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_init_worker,
                                   initargs=(os.getpid(),))

    def _fill(self) -> None:
        while self.pending and len(self.inflight) < 2 * self.workers:
            t = self.pending.popleft()
            self.inflight[self.pool.submit(run_task, t)] = t

    def rows(self) -> Iterator[list[dict[str, Any]]]:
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

    def _isolated(self, task: Task) -> list[dict[str, Any]]:
        self.pool = self._new_pool(1)
        try:
            return self.pool.submit(run_task, task).result()
        except BrokenProcessPool:
            return [error_row(task, RuntimeError("the worker process died while running this episode"))]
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
def _pool_sweep(tasks: Sequence[Task], workers: int) -> Iterator[Iterator[list[dict[str, Any]]]]:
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


@contextlib.contextmanager
def _ray_sweep(tasks: Sequence[Task], workers: int, address: str | None) -> Iterator[Iterator[list[dict[str, Any]]]]:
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


def _ray_completed(ray: Any, refs: Mapping[Any, Task]) -> Iterator[list[dict[str, Any]]]:
    pending = list(refs)
    while pending:
        done, pending = ray.wait(pending, num_returns=1)
        for ref in done:
            try:
                yield ray.get(ref)
            except Exception as exc:  # a worker died or the task was lost: an error row
                yield [error_row(refs[ref], exc)]
