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
import secrets
import stat
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from ebapf_sim.bench.backends import check_backend, open_sweep
from ebapf_sim.bench.plan import ROW_FIELDS, BenchError, Task, params_json
from ebapf_sim.fileio import OutputWriteError, UnwritablePathError, check_writable, write_all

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
            check_csv_header(csv_path)  # not results at all: said so
            if path.suffix == ".jsonl" and not _holds_rows(path):
                raise BenchError(f"--out {csv_path}: {path} (its JSON Lines file) exists and holds no results; "
                                 "not overwritten: give another --out, or --force to overwrite it")
            raise BenchError(f"--out: {path} already holds results; continue it with --resume or overwrite "
                             "it with --force")
    if resume:
        check_csv_header(csv_path)
        jl = jsonl_path(csv_path)
        if jl.exists() and jl.stat().st_size and not _holds_rows(jl):  # a resume rewrites it: not someone else's
            raise BenchError(f"--out {csv_path}: {jl} (its JSON Lines file) holds no results; not resumed, not "
                             "overwritten: give another --out, or remove that file")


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
    """Streams rows to ``FILE.csv`` and ``FILE.jsonl``: each row one whole line, written and fsynced.

    The JSON Lines file is written first (it is what :func:`read_rows` prefers, with types); a
    line is formatted completely before it is written, so an interrupted sweep leaves whole rows.
    A write that fails (a full disk) truncates both files back to the last whole row and raises
    :class:`~ebapf_sim.fileio.OutputWriteError`; files this writer created and that hold no row
    are removed, so no file is left that looks like results but is not.
    """

    def __init__(self, csv_path: Path, *, append: bool = False):
        """Open (``append``) or create/truncate both files; write the CSV header to an empty file."""
        self.csv_path = csv_path
        self.rows = 0
        self._created = not append
        self._paths = (jsonl_path(csv_path), csv_path)
        flags = os.O_WRONLY | os.O_CREAT | (os.O_APPEND if append else os.O_TRUNC) | getattr(os, "O_CLOEXEC", 0)
        self._fds: list[int] = []
        try:
            for path in self._paths:
                self._fds.append(os.open(path, flags, 0o644))
            if os.fstat(self._fds[1]).st_size == 0:
                self._write_lines(None, _csv_line(ROW_FIELDS))
        except OSError as exc:
            self._fail(exc, self._paths[len(self._fds) - 1] if self._fds else self._paths[0])

    def write(self, row: Mapping[str, Any]) -> None:
        """Append one row to both files and make it durable."""
        jl = json.dumps(jsonable_row({k: row.get(k) for k in ROW_FIELDS}), allow_nan=False) + "\n"
        self._write_lines(jl, _csv_line(row.get(k) for k in ROW_FIELDS))
        self.rows += 1

    def _write_lines(self, jl: str | None, csv_line: str) -> None:
        marks = [os.lseek(fd, 0, os.SEEK_END) for fd in self._fds]
        done = 0
        try:
            for fd, line in zip(self._fds, (jl, csv_line), strict=True):
                if line is not None:
                    write_all(fd, line.encode("utf-8"))
                    os.fsync(fd)
                done += 1
        except OSError as exc:
            for fd, mark in zip(self._fds, marks, strict=True):  # back to the last whole row (needs no space)
                with contextlib.suppress(OSError):
                    os.ftruncate(fd, mark)
            self._fail(exc, self._paths[done])

    def _fail(self, exc: OSError, path: Path) -> None:
        self.close()
        if self._created and self.rows == 0:
            for p in self._paths:
                with contextlib.suppress(OSError):
                    p.unlink()
            tail = "; nothing was written (the result files were removed)"
        else:
            tail = "; the result files keep their whole rows (finish with --resume)"
        raise OutputWriteError(path, exc, what="cannot write the results", tail=tail) from None

    def close(self) -> None:
        """Close both files."""
        fds, self._fds = self._fds, []
        for fd in fds:
            with contextlib.suppress(OSError):
                os.close(fd)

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
        try:
            row[k] = None if s == "" else _CSV_TYPES.get(k, str)(s)
        except ValueError:  # e.g. a seed "x": left as text, refused by _unusable
            row[k] = s
    return row


_IDENTITY = ("world", "controller", "seed", "params")
_INT_FIELDS = ("seed", "steps", "collisions", "equilibria", "sources_injected")
_FLOAT_FIELDS = ("sim_time_s", "path_length_m", "optimal_length_m", "min_clearance_m", "wall_time_s")
_OUTCOMES = ("reached_goal", "stalled", "timeout", "interrupted")


def _unusable(row: object) -> str | None:
    """Why a row read back cannot be kept (``None``: it can), in a few words."""
    if not isinstance(row, dict):
        return f"not a row object ({type(row).__name__})"
    for k in ("world", "controller"):
        if not isinstance(row.get(k), str) or not row[k]:
            return f"no {k}"
    seed = row.get("seed")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        return f"seed {seed!r} is not a non-negative integer"
    params = row.get("params")
    try:
        if not isinstance(params, str) or not isinstance(json.loads(params), dict):
            raise ValueError
    except ValueError:
        return f"params {params!r} is not a JSON object"
    if row.get("error") is not None and not isinstance(row["error"], str):
        return "error is not text"
    if row.get("error"):
        return None  # an error row: its result fields are empty (it is run again anyway)
    if row.get("outcome") not in _OUTCOMES:
        return f"outcome {row.get('outcome')!r} is not one of {', '.join(_OUTCOMES)}"
    if not isinstance(row.get("reached_goal"), bool):
        return "reached_goal is not true or false"
    for k in _INT_FIELDS:
        if isinstance(row.get(k), bool) or not isinstance(row.get(k), int):
            return f"{k} {row[k]!r} is not an integer"
    budget = row.get("max_steps")
    if budget is not None and (isinstance(budget, bool) or not isinstance(budget, int)):
        return f"max_steps {row['max_steps']!r} is not an integer"
    for k in _FLOAT_FIELDS:
        if k in row and row[k] is not None and (isinstance(row[k], bool) or not isinstance(row[k], int | float)):
            return f"{k} {row[k]!r} is not a number"
    return None


class Skipped:
    """What reading a result file left out: how many lines, and the first one's place and reason."""

    def __init__(self) -> None:
        self.count = 0
        self.first: str | None = None

    def add(self, where: str, why: str) -> None:
        self.count += 1
        if self.first is None:
            self.first = f"{where}: {why}"

    def __str__(self) -> str:
        return f"{self.count} unusable line{'s' if self.count != 1 else ''} (first: {self.first})"


_OLD_HEADERS = (
    ("world", "controller", "seed", "reached_goal", "outcome", "steps", "sim_time_s", "path_length_m",
     "optimal_length_m", "collisions", "min_clearance_m", "equilibria", "sources_injected", "wall_time_s", "params",
     "error"),  # the first version's
    ("world", "controller", "seed", "reached_goal", "outcome", "steps", "max_steps", "sim_time_s", "path_length_m",
     "optimal_length_m", "collisions", "min_clearance_m", "equilibria", "sources_injected", "wall_time_s", "params",
     "error"),  # with max_steps, before robot and contacts_*
)
"""The headers older versions of ``ebapf bench`` wrote: their files are resumed (a missing column is ``None``)."""


def _csv_header(csv_path: Path) -> str:
    """The first line of ``csv_path`` (at most 64 KiB of it)."""
    with csv_path.open("rb") as f:
        return f.readline(1 << 16).decode("utf-8", errors="replace").strip("\r\n")


def _header_problem(first: str) -> str | None:
    """What is wrong with the header line ``first`` of a result CSV, in a few words (``None``: nothing)."""
    columns = next(csv.reader([first]), [])
    known = (ROW_FIELDS, *_OLD_HEADERS)
    if tuple(columns) in known:
        return None
    if not set(_IDENTITY) <= set(columns):
        return f"its header is {first if len(first) <= 60 else first[:57] + '...'!r}"
    unknown = [c for c in columns if c not in ROW_FIELDS]
    if unknown:
        return f"its header has {', '.join(map(repr, unknown))}: not a result column"
    if len(columns) != len(set(columns)):
        return "its header repeats a column"
    closest = min(known, key=lambda header: len(set(header) ^ set(columns)))  # the version it resembles most
    missing = [c for c in closest if c not in columns]
    if missing:
        return f"its header has no {', '.join(missing)} column{'s' if len(missing) > 1 else ''}"
    if set(columns) == set(closest):
        return "its header has the result columns in another order"
    return "its header mixes the columns of different versions"


def csv_header_problem(csv_path: Path) -> str | None:
    """What makes ``csv_path`` not a result file of ``ebapf bench``, in a few words (``None``: nothing, or it does
    not exist or is empty)."""
    if not csv_path.exists() or csv_path.stat().st_size == 0:
        return None
    return _header_problem(_csv_header(csv_path))


def check_csv_header(csv_path: Path) -> None:
    """Raise :class:`BenchError` if ``csv_path`` exists, is not empty and is not a result file of ``ebapf bench``.

    Its header must be exactly the one this version writes (:data:`ROW_FIELDS`) or one an older
    version wrote (:data:`_OLD_HEADERS`); any other (a column missing, added or moved) is refused.
    """
    problem = csv_header_problem(csv_path)
    if problem is not None:
        raise BenchError(f"--out {csv_path}: not the result file of a sweep ({problem}); not overwritten: give "
                         "another --out, or --force to overwrite it")


def _holds_rows(jl: Path) -> bool:
    """Whether the JSON Lines file ``jl`` begins with a row (an object with a world and a controller)."""
    with jl.open("rb") as f:
        first = f.readline(1 << 20)
    try:
        obj = json.loads(first.decode("utf-8"))
    except (UnicodeDecodeError, ValueError):
        return False
    return isinstance(obj, dict) and "world" in obj and "controller" in obj


def read_rows(csv_path: Path, skipped: Skipped | None = None) -> list[Row]:
    """The rows a previous sweep wrote: from the JSON Lines file if there is one, else from the CSV.

    A last line without its newline (a sweep killed mid-write) is dropped silently; any other line
    that is not a usable row (not JSON, not an object, no world or controller, a seed that is not
    an integer, ``params`` that are not a JSON object, fields of the wrong type, bytes that are not
    UTF-8) is skipped and counted in ``skipped``. A column the file does not have (written by an
    older version) is ``None``.
    """
    skipped = skipped if skipped is not None else Skipped()
    jl = jsonl_path(csv_path)
    rows: list[Row] = []
    if jl.exists():
        lines = jl.read_bytes().split(b"\n")
        for n, raw in enumerate(lines[:-1], start=1):  # the last item follows the last newline
            try:
                obj = json.loads(raw.decode("utf-8"))
            except (UnicodeDecodeError, ValueError):
                skipped.add(f"{jl.name} line {n}", "not JSON")
                continue
            why = _unusable(obj)
            if why is None:
                rows.append({k: obj.get(k) for k in ROW_FIELDS})
            else:
                skipped.add(f"{jl.name} line {n}", why)
        return rows
    if csv_path.exists():
        check_csv_header(csv_path)
        text = csv_path.read_bytes().decode("utf-8", errors="replace")
        if not text.endswith("\n"):
            text = text[: text.rfind("\n") + 1]
        try:
            records = list(csv.DictReader(io.StringIO(text)))
        except csv.Error as exc:
            skipped.add(csv_path.name, f"not CSV ({exc})")
            return []
        for n, raw in enumerate(records, start=2):
            row = _from_csv(raw)
            why = "NUL or unreadable bytes" if any("\ufffd" in (v or "") for v in raw.values() if
                                                   isinstance(v, str)) else _unusable(row)
            if why is None:
                rows.append(row)
            else:
                skipped.add(f"{csv_path.name} line {n}", why)
    return rows


def row_key(row: Mapping[str, Any]) -> tuple[str, str, int, str]:
    """(world, controller, seed, params) of a row, with ``params`` in canonical form."""
    return str(row["world"]), str(row["controller"]), int(row["seed"]), params_json(json.loads(row["params"] or "{}"))


def robot_key(row: Mapping[str, Any]) -> tuple[str, str, int, str, int]:
    """:func:`row_key` plus the row's robot (0 for a row written before robots had a column)."""
    return (*row_key(row), int(row.get("robot") or 0))


def finished_rows(csv_path: Path, skipped: Skipped | None = None) -> list[Row]:
    """A previous sweep's finished rows (read only): their tasks need not run again.

    Error rows are left out (those episodes run again: the error may have been transient, or
    fixed since), as are partial lines, unusable lines (counted in ``skipped``) and duplicates
    (the last row of a key and robot wins).
    """
    return list({robot_key(r): r for r in read_rows(csv_path, skipped) if not r.get("error")}.values())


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
    _rewrite(csv_path, rows)
    return rows


def _rewrite(csv_path: Path, rows: Sequence[Mapping[str, Any]]) -> None:
    try:
        rewrite_results(csv_path, rows)
    except OSError as exc:  # write_atomic left the old file in place
        raise OutputWriteError(exc.filename or csv_path, exc, what="cannot rewrite the results",
                               tail="; the result files are unchanged") from None


def write_atomic(path: Path, text: str) -> None:
    """Write ``text`` to a temporary file beside ``path``, fsync it, then rename it over ``path``.

    The file keeps the mode of the one it replaces; a new file gets ``0o666`` less the umask (the
    temporary file is created as ``open`` creates a file).
    """
    try:
        keep = stat.S_IMODE(os.stat(path).st_mode)
    except FileNotFoundError:
        keep = None
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0), 0o666)  # less the umask
    try:
        if keep is not None:
            os.chmod(tmp, keep)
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
              on_row: Callable[[Row], None] | None = None,
              on_skipped: Callable[[Skipped], None] | None = None) -> list[Row]:
    """Run a sweep, streaming its rows to ``out`` (CSV) and the JSON Lines file beside it.

    In order:

    1. The options are checked (:func:`check_sweep`); nothing is written on an error.
    2. With ``resume``, the finished rows already in the files (:func:`finished_rows`) are kept,
       and the tasks they answer are not run again (error rows are). Unusable lines are dropped and
       passed, counted, to ``on_skipped``; rows of tasks that are not in this plan (another sweep's
       file) are refused with :class:`BenchError`.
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
        on_skipped: called once, before the backend starts, when a resumed file had unusable lines.

    Returns:
        One row per task, in plan order (kept rows and new ones).

    Raises:
        BenchError: on bad options, another sweep's file or a backend that cannot start (nothing written).
        OutputWriteError: a result file could not be written (one line naming it and the OS error;
            the files keep their whole rows, or are removed if they hold none).
    """
    check_sweep(out, backend=backend, address=address, resume=resume, force=force)
    order = {t.key: i for i, t in enumerate(tasks)}
    robots = {t.key: len(t.world.agents) for t in tasks}
    skipped = Skipped()
    kept = finished_rows(out, skipped) if resume else None
    foreign = [r for r in kept or [] if row_key(r) not in order]
    if foreign:
        r = foreign[0]
        raise BenchError(f"--out {out}: {len(foreign)} of its rows belong to another sweep (e.g. {r['world']} · "
                         f"{r['controller']} · seed {r['seed']} · params {r['params']}); give another --out, "
                         "or --force to overwrite it")
    if skipped.count and on_skipped is not None:
        on_skipped(skipped)
    have: dict[tuple, int] = {}
    for r in kept or []:
        have[row_key(r)] = have.get(row_key(r), 0) + 1
    done = {key for key, n in have.items() if key in order and n == robots[key]}  # every robot's row is there
    previous = [r for r in kept or [] if row_key(r) in done]
    todo = [t for t in tasks if t.key not in done]
    rows: list[Row] = []
    with open_sweep(todo, workers=workers, backend=backend, address=address) as results:
        if kept is not None:
            _rewrite(out, previous)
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
