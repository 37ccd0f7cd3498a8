"""Output files: checks made before anything is written (so a bad path fails before the work starts),
and :class:`OutputWriteError`, the one error a write that fails later (a full disk) becomes."""

from __future__ import annotations

import contextlib
import errno
import os
from pathlib import Path

WRITE_FAILURE_EXIT = 1
"""The exit status of a command whose output could not be written (bad input is 2, an interrupt 130)."""


class OutputWriteError(OSError):
    """An output file that could not be written (full disk, I/O error, device gone).

    ``str()`` is one line: ``PATH: WHAT (OS error)[TAIL]``, e.g.
    ``out.rrd: cannot write the recording (No space left on device); the incomplete recording was removed``.
    """

    def __init__(self, path: str | os.PathLike, cause: OSError, *, what: str = "cannot write", tail: str = ""):
        super().__init__(cause.errno, cause.strerror or str(cause), os.fspath(path))
        self.path, self.cause, self.what, self.tail = Path(path), cause, what, tail

    def __str__(self) -> str:
        reason = os.strerror(self.errno) if self.errno else str(self.cause)
        return f"{self.path}: {self.what} ({reason}){self.tail}"


class UnwritablePathError(ValueError):
    """A file that cannot be created or overwritten; the message is one line that names the path."""


def check_writable(path: str | os.PathLike) -> Path:
    """Check, without changing anything, that a file can be created or overwritten at ``path``.

    Beyond the permission checks, the file is really opened for writing (created and removed again
    when it did not exist; opened without truncation when it does), so that ``/proc/x``, ``/sys/x``
    or a read-only device fail here, before any work, rather than when the output is written.

    Args:
        path: the file (it may exist; relative paths are relative to the current directory).

    Returns:
        ``path`` as a :class:`~pathlib.Path` (``~`` is not expanded).

    Raises:
        UnwritablePathError: ``path`` is a directory, its parent does not exist or is not a
            directory or is not writable, or the file exists and is not writable. The message reads
            ``PATH: what is wrong``.
    """
    p = Path(path)
    if p.is_dir():
        raise UnwritablePathError(f"{p}: is a directory, expected a file path")
    parent = p.parent
    if not parent.exists():
        raise UnwritablePathError(f"{p}: directory {parent} does not exist")
    if not parent.is_dir():
        raise UnwritablePathError(f"{p}: {parent} is not a directory")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise UnwritablePathError(f"{p}: directory {parent} is not writable")
    if p.exists() and not p.is_file():  # opening a FIFO for writing would wait for a reader
        raise UnwritablePathError(f"{p}: not a regular file (a FIFO, a device or a socket), expected a file path")
    if p.exists() and not os.access(p, os.W_OK):
        raise UnwritablePathError(f"{p}: file is not writable")
    _probe(p)
    return p


def _probe(p: Path) -> None:
    existed = p.exists()
    flags = os.O_WRONLY | (0 if existed else os.O_CREAT | os.O_EXCL) | getattr(os, "O_CLOEXEC", 0)
    try:
        fd = os.open(p, flags, 0o644)
    except FileExistsError:  # created meanwhile by someone else: it exists, writable or not
        return
    except OSError as exc:
        raise UnwritablePathError(f"{p}: cannot be written ({exc.strerror or errno.errorcode.get(exc.errno, exc)})"
                                  ) from None
    os.close(fd)
    if not existed:
        with contextlib.suppress(OSError):
            p.unlink()


def write_all(fd: int, data: bytes) -> None:
    """Write all of ``data`` to the file descriptor ``fd`` (``os.write`` may write less); a write that
    makes no progress is a full device (``ENOSPC``)."""
    write_all_of(fd, [data])


_IOV_MAX = 512  # buffers per writev call (POSIX guarantees at least 16; Linux takes 1024)


def write_all_of(fd: int, parts: list) -> None:
    """Write all of ``parts`` (bytes-like objects, in order) to ``fd`` with as few calls as they allow
    (``os.writev``; each call may write less than it was given); no progress is a full device (``ENOSPC``)."""
    views = [v for v in (memoryview(p).cast("B") for p in parts) if v.nbytes]
    while views:
        n = os.writev(fd, views[:_IOV_MAX])
        if n == 0:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        k = 0
        while k < len(views) and n >= views[k].nbytes:
            n -= views[k].nbytes
            k += 1
        del views[:k]
        if n:
            views[0] = views[0][n:]
