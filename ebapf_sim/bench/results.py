"""Result files: every row streamed to ``FILE.csv`` and ``FILE.jsonl`` as episodes finish, read back
to resume a sweep, and :func:`run_sweep`, which owns their lifecycle.

A row is identified by (world, controller, seed, params) (:func:`row_key`). The JSON Lines file keeps
the types and is what a resume reads; the CSV is read when it is alone.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
import os
import tempfile
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from ebapf_sim.bench.backends import check_backend, open_sweep
from ebapf_sim.bench.plan import ROW_FIELDS, BenchError, Task, params_json
from ebapf_sim.fileio import UnwritablePathError, check_writable

Row = dict[str, Any]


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
        try:
            check_writable(path)
        except UnwritablePathError as exc:
            raise BenchError(f"--out: {exc}") from None
        if path.exists() and path.stat().st_size and not (resume or force):
            raise BenchError(f"--out: {path} already holds results; continue it with --resume or overwrite "
                             "it with --force")


def check_sweep(csv_path: Path, *, backend: str = "local", address: str | None = None, resume: bool = False,
                force: bool = False) -> None:
    """Check a sweep's options and output files without starting or writing anything.

    Raises:
        BenchError: on ``resume`` with ``force``, a bad backend choice or an output that cannot be written.
    """
    if resume and force:
        raise BenchError("--resume and --force: choose one")
    check_backend(backend, address)
    check_out_path(csv_path, resume=resume, force=force)


def jsonable_row(row: Mapping[str, Any]) -> Row:
    """A row (or any flat result dict) with non-finite floats as ``None`` (JSON has no inf/NaN)."""
    return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in row.items()}


def _csv_line(values: Iterable[Any]) -> str:
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow(["" if v is None else v for v in values])
    return buf.getvalue()


class ResultWriter:
    """Streams rows to ``FILE.csv`` and ``FILE.jsonl``: each row one whole line, flushed and fsynced.

    The JSON Lines file is written first (it is what :func:`read_rows` prefers, with types); a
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


_CSV_TYPES = {"seed": int, "robot": int, "steps": int, "max_steps": int, "collisions": int, "contacts_static": int,
              "contacts_mover": int, "contacts_robot": int, "equilibria": int,
              "sources_injected": int, "sim_time_s": float, "path_length_m": float, "optimal_length_m": float,
              "min_clearance_m": float, "wall_time_s": float, "reached_goal": lambda s: s.lower() == "true"}


def _from_csv(raw: Mapping[str, str]) -> Row:
    row: Row = {}
    for k in ROW_FIELDS:
        s = raw.get(k) or ""
        row[k] = None if s == "" else _CSV_TYPES.get(k, str)(s)
    return row


def read_rows(csv_path: Path) -> list[Row]:
    """The rows a previous sweep wrote: from the JSON Lines file if there is one, else from the CSV.

    A last line without its newline (a sweep killed mid-write) or an unreadable line is skipped; a
    column the file does not have (written by an older version) is ``None``.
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


def robot_key(row: Mapping[str, Any]) -> tuple[str, str, int, str, int]:
    """:func:`row_key` plus the row's robot (0 for a row written before robots had a column)."""
    return (*row_key(row), int(row.get("robot") or 0))


def finished_rows(csv_path: Path) -> list[Row]:
    """A previous sweep's finished rows (read only): their tasks need not run again.

    Error rows are left out (those episodes run again: the error may have been transient, or
    fixed since), as are partial lines and duplicates (the last row of a key and robot wins).
    """
    return list({robot_key(r): r for r in read_rows(csv_path) if not r.get("error")}.values())


def rewrite_results(csv_path: Path, rows: Sequence[Mapping[str, Any]]) -> None:
    """Atomically replace both result files with exactly ``rows`` (then append to them to resume)."""
    write_atomic(jsonl_path(csv_path), "".join(json.dumps(jsonable_row({k: r.get(k) for k in ROW_FIELDS}),
                                                          allow_nan=False) + "\n" for r in rows))
    write_atomic(csv_path, _csv_line(ROW_FIELDS) + "".join(_csv_line(r.get(k) for k in ROW_FIELDS) for r in rows))


def resume(csv_path: Path) -> list[Row]:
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


def comparable(row: Mapping[str, Any]) -> Row:
    """A row without its wall time: what must agree between serial, parallel and Ray runs."""
    return {k: v for k, v in row.items() if k != "wall_time_s"}


def run_sweep(tasks: Sequence[Task], out: Path, *, resume: bool = False, force: bool = False, workers: int = 1,
              backend: str = "local", address: str | None = None,
              on_start: Callable[[int, int], None] | None = None,
              on_row: Callable[[Row], None] | None = None) -> list[Row]:
    """Run a sweep, streaming its rows to ``out`` (CSV) and the JSON Lines file beside it.

    In order:

    1. The options are checked (:func:`check_sweep`); nothing is written on an error.
    2. With ``resume``, the finished rows already in the files (:func:`finished_rows`) are kept,
       and the tasks they answer are not run again (error rows are).
    3. The backend starts (:func:`~ebapf_sim.bench.backends.open_sweep`). Only then are the files
       touched: with ``resume`` both are rewritten to hold the kept rows and appended to, else
       they are created (or, with ``force``, truncated).
    4. ``on_start(kept, to_run)`` is called with the number of tasks answered by kept rows and the
       number to run; then each row, as it finishes, is written and passed to ``on_row``.

    An interrupt (``KeyboardInterrupt``) stops the workers and propagates; every row finished
    until then is in both files (``resume`` finishes the sweep).

    Args:
        tasks: the plan (:func:`~ebapf_sim.bench.plan.plan_tasks`).
        out: the CSV file.
        resume: keep the finished rows of ``out`` and run only the missing tasks.
        force: overwrite results in ``out``.
        workers: parallel episodes (``1``: in this process).
        backend: ``local`` or ``ray``.
        address: Ray cluster address (``ray`` backend).
        on_start: called once the backend is up, before the first row.
        on_row: called with each new row.

    Returns:
        One row per task, in plan order (kept rows and new ones).

    Raises:
        BenchError: on bad options or a backend that cannot start (nothing written).
    """
    check_sweep(out, backend=backend, address=address, resume=resume, force=force)
    order = {t.key: i for i, t in enumerate(tasks)}
    robots = {t.key: len(t.world.agents) for t in tasks}
    kept = finished_rows(out) if resume else None
    have: dict[tuple, int] = {}
    for r in kept or []:
        have[row_key(r)] = have.get(row_key(r), 0) + 1
    done = {key for key, n in have.items() if key in order and n == robots[key]}  # every robot's row is there
    previous = [r for r in kept or [] if row_key(r) in done]
    todo = [t for t in tasks if t.key not in done]
    rows: list[Row] = []
    with open_sweep(todo, workers=workers, backend=backend, address=address) as results:
        if kept is not None:
            rewrite_results(out, [r for r in kept if row_key(r) in done or row_key(r) not in order])
        with ResultWriter(out, append=kept is not None) as writer:
            if on_start is not None:
                on_start(len(done), len(todo))
            for task_rows in results:
                for row in task_rows:
                    writer.write(row)
                    rows.append(row)
                    if on_row is not None:
                        on_row(row)
    return sorted(previous + rows, key=lambda r: (order[row_key(r)], int(r.get("robot") or 0)))
