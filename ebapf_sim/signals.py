"""Turning SIGTERM into KeyboardInterrupt, so interrupted runs finalise their files; the command line's
start-up, so that a signal at any moment (even while the modules are imported) ends it the same way; and
its exit, which skips the interpreter's teardown."""

from __future__ import annotations

import _thread
import atexit
import contextlib
import os
import signal
import sys
import threading
import time
from collections.abc import Iterator
from typing import Any, NoReturn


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


def _interrupt_soon() -> None:
    time.sleep(0.01)
    _thread.interrupt_main()


def cli_startup() -> None:
    """Make SIGINT and SIGTERM end the command line with one line and exit 130, from now on.

    Called first thing when the ``ebapf`` command (or ``python -m ebapf_sim``) starts, before the
    heavy imports: SIGTERM raises ``KeyboardInterrupt`` as Ctrl-C does, and a ``KeyboardInterrupt``
    nobody handles (one during the imports, say) prints ``interrupted`` instead of a traceback and
    exits 130. The commands' own handlers (which finalise recordings and keep rows) run as before. A
    ``KeyboardInterrupt`` that Python could only print and drop (raised inside a callback from C code) is
    raised again in the main thread.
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
    previous_unraisable = sys.unraisablehook

    def unraisable(info: Any) -> None:
        # a Ctrl-C that lands in a callback from C (numba loading its cache at the first call of a kernel) would
        # be printed and dropped, and the command would go on: raise it again, in the main thread, once this hook
        # has returned (from another thread: in the hook itself it would be dropped again)
        if info.exc_type is not None and issubclass(info.exc_type, KeyboardInterrupt):
            _thread.start_new_thread(_interrupt_soon, ())  # (a Thread's start() waits: the hook would get it)
            return
        previous_unraisable(info)

    sys.unraisablehook = unraisable


def cli_exit(code: object) -> NoReturn:
    """End the command-line process with ``code`` (as ``sys.exit(code)`` would), without tearing the
    interpreter down.

    A finished command has closed every file it wrote (recorders finalise their ``.rrd``, result
    writers their rows); what Python would still do is run the ``atexit`` handlers (Ray's shutdown,
    multiprocessing's, logging's: run here), flush stdio (done here) and then free every module and
    object one by one, which with numba's compiler, rerun and scipy loaded takes 0.3-0.4 s of every
    command (``tools/bench_step.py --first-run``: ``exit_s``). That last part is skipped with
    ``os._exit``. Only for the ``ebapf`` process itself (:func:`started_as_cli`) and only when no other
    non-daemon thread runs (Python would wait for it); otherwise this is ``sys.exit(code)``.
    """
    run_exitfuncs = getattr(atexit, "_run_exitfuncs", None)
    others = [t for t in threading.enumerate() if t is not threading.main_thread() and not t.daemon]
    if not started_as_cli() or others or run_exitfuncs is None:
        sys.exit(code)
    if code is None:
        status = 0
    elif isinstance(code, int):
        status = code
    else:  # sys.exit("message"): the message on stderr, status 1
        sys.stderr.write(f"{code}\n")
        status = 1
    run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):  # a closed pipe (ebapf ... | head) must not change the status
            stream.flush()
    os._exit(status & 0xFF)


def started_as_cli() -> bool:
    """Whether this process is the ``ebapf`` command or ``python -m ebapf_sim`` (known before any import)."""
    orig = list(getattr(sys, "orig_argv", []))
    for i, arg in enumerate(orig[:-1]):
        if arg == "-m":
            return orig[i + 1] == "ebapf_sim"
    return bool(sys.argv) and os.path.basename(sys.argv[0]) in ("ebapf", "ebapf.exe", "ebapf-script.py")
