"""Turning SIGTERM into KeyboardInterrupt, so interrupted runs finalise their files; and the command
line's start-up, so that a signal at any moment (even while the modules are imported) ends it the same way."""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
from collections.abc import Iterator
from typing import Any


@contextlib.contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """Inside the block, SIGTERM raises KeyboardInterrupt (as Ctrl-C does).

    The episode loop's ``finally`` then calls ``Recorder.end``, which closes the recording and leaves
    a valid ``.rrd``; bench sweeps keep the rows written so far. Outside the main thread (where
    handlers cannot be set) this does nothing.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def _raise(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt(f"signal {signum}")

    previous = signal.signal(signal.SIGTERM, _raise)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


INTERRUPT_EXIT = 130
"""The exit status of an interrupted command (Ctrl-C or SIGTERM), at any moment of its run."""


def _raise_interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt(f"signal {signum}")


def cli_startup() -> None:
    """Make SIGINT and SIGTERM end the command line with one line and exit 130, from now on.

    Called first thing when the ``ebapf`` command (or ``python -m ebapf_sim``) starts, before the
    heavy imports: SIGTERM raises ``KeyboardInterrupt`` as Ctrl-C does, and a ``KeyboardInterrupt``
    nobody handles (one during the imports, say) prints ``interrupted`` instead of a traceback and
    exits 130. The commands' own handlers (which finalise recordings and keep rows) run as before.
    """
    if threading.current_thread() is not threading.main_thread():
        return
    signal.signal(signal.SIGTERM, _raise_interrupt)
    previous = sys.excepthook

    def hook(kind: type[BaseException], value: BaseException, tb: Any) -> None:
        if issubclass(kind, KeyboardInterrupt):
            with contextlib.suppress(Exception):
                sys.stderr.write("interrupted\n")
                sys.stderr.flush()
            os._exit(INTERRUPT_EXIT)
        previous(kind, value, tb)

    sys.excepthook = hook


def started_as_cli() -> bool:
    """Whether this process is the ``ebapf`` command or ``python -m ebapf_sim`` (known before any import)."""
    orig = list(getattr(sys, "orig_argv", []))
    for i, arg in enumerate(orig[:-1]):
        if arg == "-m":
            return orig[i + 1] == "ebapf_sim"
    return bool(sys.argv) and os.path.basename(sys.argv[0]) in ("ebapf", "ebapf.exe", "ebapf-script.py")
