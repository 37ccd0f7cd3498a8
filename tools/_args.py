"""What the tools' command lines share: argparse ``type=`` validators and one-line errors.

    from _args import ArgumentParser, one_line, positive_int   # tools run as ``python tools/X.py``

A bad argument is one line on stderr, ``PROG: error: MESSAGE`` (naming the argument), exit status 2,
before anything is written. The validators import the package only when called.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
from collections.abc import Iterator
from pathlib import Path


class ArgumentParser(argparse.ArgumentParser):
    """argparse with one-line errors (``PROG: error: MESSAGE``, exit 2) instead of the usage and the error."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {' '.join(str(message).split())}\n")


_ERRORS = (("ebapf_sim.world.spec", "WorldError"), ("ebapf_sim.controllers.registry", "ParamError"),
           ("ebapf_sim.bench.plan", "BenchError"), ("ebapf_sim.limits", "LimitError"),
           ("ebapf_sim.fileio", "UnwritablePathError"))
"""The package's bad-input errors (each a ``ValueError`` whose message is one line naming what is wrong)."""


@contextlib.contextmanager
def one_line(parser: argparse.ArgumentParser, *errors: type[BaseException]) -> Iterator[None]:
    """Turn the package's bad-input errors (:data:`_ERRORS`) and ``errors`` into ``parser.error``: one line, exit 2.
    (A module that was never imported raised nothing, so none is imported here.)"""
    try:
        yield
    except errors as exc:
        parser.error(str(exc))
    except ValueError as exc:
        if not any(isinstance(exc, getattr(sys.modules[m], name)) for m, name in _ERRORS if m in sys.modules):
            raise
        parser.error(str(exc))


def _int(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None


def int_at_least(lo: int):
    """A ``type=`` for an integer ``>= lo``."""
    def check(text: str) -> int:
        value = _int(text)
        if value < lo:
            raise argparse.ArgumentTypeError(f"must be >= {lo} (got {value})")
        return value
    check.__name__ = f"int_at_least_{lo}"
    return check


positive_int = int_at_least(1)
nonneg_int = int_at_least(0)


def int_in(lo: int, hi: int):
    """A ``type=`` for an integer in ``[lo, hi]``."""
    def check(text: str) -> int:
        value = _int(text)
        if not lo <= value <= hi:
            raise argparse.ArgumentTypeError(f"must be in [{lo}, {hi}] (got {value})")
        return value
    return check


def int_list(lo: int = 0, hi: int | None = None):
    """A ``type=`` for a comma-separated list of integers ``>= lo`` (and ``<= hi``), at least one."""
    each = int_at_least(lo) if hi is None else int_in(lo, hi)

    def check(text: str) -> list[int]:
        values = [each(v) for v in text.split(",") if v.strip()]
        if not values:
            raise argparse.ArgumentTypeError("expected a comma-separated list of integers, got none")
        return values
    return check


def names_in(choices, what: str = "name"):
    """A ``type=`` for a comma-separated list of names out of ``choices`` (at least one)."""
    def check(text: str) -> list[str]:
        names = [n.strip() for n in text.split(",") if n.strip()]
        bad = [n for n in names if n not in choices]
        if bad or not names:
            said = f"unknown {what} {', '.join(map(repr, bad))}" if bad else f"no {what} given"
            raise argparse.ArgumentTypeError(f"{said}; choose from {', '.join(choices)}")
        return names
    return check


def controllers(text: str, extra: tuple[str, ...] = ()) -> list[str]:
    """A ``type=`` for comma-separated registered controller names (plus ``extra`` labels)."""
    from ebapf_sim.controllers import ParamError, controller_class

    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise argparse.ArgumentTypeError("no controller given")
    for n in names:
        if n not in extra:
            try:
                controller_class(n)
            except ParamError as exc:
                raise argparse.ArgumentTypeError(str(exc) + (f", {', '.join(extra)}" if extra else "")) from None
    return names


def controller(text: str) -> str:
    """A ``type=`` for one registered controller name."""
    names = controllers(text)
    if len(names) != 1:
        raise argparse.ArgumentTypeError(f"expected one controller, got {text!r}")
    return names[0]


def _path(text: str, kind: str) -> Path:
    p = Path(text)
    if not p.exists():
        raise argparse.ArgumentTypeError(f"{p}: no such {'file or directory' if kind == 'any' else kind}")
    if kind == "file" and not p.is_file():
        raise argparse.ArgumentTypeError(f"{p}: not a file")
    if kind == "directory" and not p.is_dir():
        raise argparse.ArgumentTypeError(f"{p}: not a directory")
    return p


def existing_path(text: str) -> Path:
    """A ``type=`` for a file or directory that exists."""
    return _path(text, "any")


def existing_dir(text: str) -> Path:
    """A ``type=`` for a directory that exists."""
    return _path(text, "directory")


def existing_file(text: str) -> Path:
    """A ``type=`` for a file that exists."""
    return _path(text, "file")


def new_or_dir(text: str) -> Path:
    """A ``type=`` for an output directory: an existing directory, or a path where nothing is yet."""
    p = Path(text)
    if p.exists() and not p.is_dir():
        raise argparse.ArgumentTypeError(f"{p}: exists and is not a directory")
    return p


def writable_file(text: str) -> Path:
    """A ``type=`` for an output file that can be written (checked now, before any work; nothing is left behind)."""
    from ebapf_sim.fileio import UnwritablePathError, check_writable

    try:
        return check_writable(text)
    except UnwritablePathError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def result_file(text: str) -> Path:
    """A ``type=`` for the CSV of a finished ``ebapf bench`` sweep (or its JSON Lines file beside it)."""
    from ebapf_sim.bench import jsonl_path
    from ebapf_sim.bench.results import csv_header_problem

    p = Path(text)
    if jsonl_path(p).is_file():
        return p
    p = existing_file(text)
    problem = csv_header_problem(p)
    if problem is not None:
        raise argparse.ArgumentTypeError(f"{p}: not the result file of a sweep ({problem})")
    return p
