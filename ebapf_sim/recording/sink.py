"""Where a recording's bytes go: rerun encodes, this module writes the file, so a write error is ours to see.

rerun's own file sink writes from a Rust thread and only logs a failure (a full disk ends the run with
exit 0 and a file ``rerun rrd verify`` rejects). Here rerun writes into a pipe instead
(``/proc/self/fd/N``, Linux) and a thread of ours copies the bytes into the file: the first
``OSError`` is kept, the rest of the stream is drained (so rerun never blocks), and
:meth:`FileSink.check` / :meth:`FileSink.finish` raise it as a :class:`RecordingWriteError` naming the
file. A recording that could not be written completely is removed: no file claims to be good when it
is not. The bytes in the file are exactly those rerun's file sink would have written.

The file is made durable (``fsync``) before it is called finished. So that the episode does not wait for
the disk at its end, the writer thread syncs the file each time :data:`SYNC_BYTES` more have been written,
while the episode runs; the last sync then only has the tail to write.
Elsewhere than Linux rerun writes the file itself (no detection).
"""

from __future__ import annotations

import contextlib
import os
import threading
from pathlib import Path
from typing import Any

from ebapf_sim.fileio import OutputWriteError, write_all

__all__ = ["FileSink", "RecordingWriteError"]

_PROC_FD = Path("/proc/self/fd")
SYNC_BYTES = 1 << 20
"""The writer thread syncs the file to disk each time this many more bytes have been written."""


class RecordingWriteError(OutputWriteError):
    """A recording that could not be written (full disk, I/O error); ``str()`` is one line naming the file."""

    def __init__(self, path: Path, cause: OSError, *, removed: bool):
        tail = "; the incomplete recording was removed" if removed else ""
        super().__init__(path, cause, what="cannot write the recording", tail=tail)
        self.removed = removed


def _write(fd: int, data: bytes) -> None:
    """Write all of ``data`` to ``fd`` (a seam for tests that inject an ``OSError``)."""
    write_all(fd, data)


class FileSink:
    """A ``.rrd`` file fed by one rerun stream through a pipe.

    Args:
        path: the file; it is created (or truncated) now. An ``OSError`` here is the caller's
            (the path was checked before the episode, so this is rare: a full or read-only device).
    """

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        self.error: OSError | None = None
        self._piped = _PROC_FD.is_dir()
        self._fd: int | None = None
        self._thread: threading.Thread | None = None
        if not self._piped:
            return
        self._fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | getattr(os, "O_CLOEXEC", 0), 0o644)
        self._read, self._write_end = os.pipe()
        with contextlib.suppress(OSError, AttributeError):  # room for rerun's writes while the thread syncs
            import fcntl  # POSIX only, as the pipe itself

            fcntl.fcntl(self._write_end, fcntl.F_SETPIPE_SZ, SYNC_BYTES)
        self._thread = threading.Thread(target=self._pump, name=f"rrd-writer {self.path.name}", daemon=True)
        self._thread.start()

    def attach(self, stream: Any, **save_kwargs: Any) -> None:
        """Make ``stream`` write into this file (``stream.save(..., **save_kwargs)``)."""
        if not self._piped:
            stream.save(self.path, **save_kwargs)
            return
        try:
            stream.save(f"{_PROC_FD}/{self._write_end}", **save_kwargs)
        finally:
            os.close(self._write_end)  # rerun holds its own descriptor now: its disconnect ends the pipe

    def _pump(self) -> None:
        unsynced = 0
        try:
            while data := os.read(self._read, 1 << 16):
                if self.error is None:
                    try:
                        _write(self._fd, data)
                        unsynced += len(data)
                        if unsynced >= SYNC_BYTES:  # on disk now, not all at the end (see the module's doc)
                            os.fdatasync(self._fd)
                            unsynced = 0
                    except OSError as exc:
                        self.error = exc
        finally:
            os.close(self._read)

    def check(self) -> None:
        """Raise :class:`RecordingWriteError` if a write has failed so far (the file is left for :meth:`finish`)."""
        if self.error is not None:
            raise RecordingWriteError(self.path, self.error, removed=False)

    def finish(self, *, remove: bool = False) -> None:
        """After the stream disconnected: wait for the last bytes, make the file durable and close it.

        With ``remove`` (the recording was abandoned) or after a write error the file is deleted;
        a write error is then raised as :class:`RecordingWriteError`.
        """
        if not self._piped or self._fd is None:
            return
        if self._thread is not None:
            self._thread.join()
        fd, self._fd = self._fd, None
        try:
            if self.error is None and not remove:
                os.fsync(fd)
        except OSError as exc:
            self.error = exc
        finally:
            with contextlib.suppress(OSError):
                os.close(fd)
        if self.error is not None or remove:
            with contextlib.suppress(OSError):
                self.path.unlink()
        if self.error is not None:
            raise RecordingWriteError(self.path, self.error, removed=True)
