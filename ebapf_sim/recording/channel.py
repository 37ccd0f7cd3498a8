"""How a recorder's messages reach the :class:`~ebapf_sim.recording.writer.Writer`: a writer process, or
this process.

By default a recording is written by a **writer process** (:class:`ProcessChannel`), started the first
time this process records and kept for the next recordings: the episode hands each batch over (pickled; its
arrays go as they are, out of band, written from their own memory by a thread of this process) and goes on
stepping while the writer turns it into columns, encodes and writes them on the machine's other core. Rerun
is then never imported by the episode's process. ``close`` waits until the file is finished (and synced);
nothing is lost when the episode's process is interrupted or killed: the writer finishes every file it was
writing when its input ends. It runs in its own session, so a Ctrl-C at the terminal reaches only the
episode, which closes its recording as ``interrupted``.

``EBAPF_RECORD_WRITER=inline`` writes in this process instead (:class:`InlineChannel`): the same messages,
the same file. It is also what happens when no writer process can be started.

Messages are the writer's methods and arguments (see :mod:`ebapf_sim.recording.writer`), pickled with
protocol 5 (arrays out of band: not copied into the pickle) and framed by their lengths
(:func:`write_frame`); a message's arrays are the writer's once it is sent (nothing here changes them
after). The writer answers a stream's ``error``, ``failed`` and ``closed`` (its own framed messages), read
by a thread of this process.
"""

from __future__ import annotations

import atexit
import collections
import contextlib
import os
import pickle
import struct
import subprocess
import sys
import threading
from pathlib import Path
from typing import Any

from ebapf_sim.fileio import write_all_of

__all__ = ["WRITER_ENV", "InlineChannel", "ProcessChannel", "channel", "pickled", "read_frame", "write_frame"]

WRITER_ENV = "EBAPF_RECORD_WRITER"
"""``process`` (the default) or ``inline``: where recordings are written (see the module's doc)."""
PENDING_MAX = 64 << 20
"""Bytes handed over and not yet taken by the writer process before a hand-over waits for it."""
SCENES_KEPT = 4
"""Worlds the writer keeps the drawing of (a recorded sweep draws the same world again)."""
_HEADER = struct.Struct("<QI")  # the pickle's bytes, its out-of-band buffers (then their lengths)
_PIPE_BYTES = 1 << 20

_lock = threading.Lock()
_current: dict[str, Any] = {}  # "process" / "inline": this process's channel of that kind


def channel() -> InlineChannel | ProcessChannel:
    """This process's channel to its writer, as :data:`WRITER_ENV` says (started on first use; again after a
    fork or if it ended). When no writer process can be started, the writer is this process."""
    kind = "inline" if os.environ.get(WRITER_ENV, "process").strip().lower() == "inline" else "process"
    with _lock:
        ch = _current.get(kind)
        if ch is None or ch.pid != os.getpid() or not ch.alive:
            ch = None
            if kind == "process":
                with contextlib.suppress(OSError):
                    ch = ProcessChannel()
            _current[kind] = ch = ch or InlineChannel()
        return ch


class _Replies:
    """What the writer said of each stream: its first error or failure, and how it closed."""

    def __init__(self) -> None:
        self._cv = threading.Condition()
        self._errors: dict[int, tuple[str, Any]] = {}
        self._closed: dict[int, Any] = {}
        self.ended: str | None = None  # the writer has gone: why

    def put(self, kind: str, sid: int, info: Any) -> None:
        with self._cv:
            if kind == "closed":
                self._closed[sid] = info
                self._errors.pop(sid, None)
                self._cv.notify_all()
            else:
                self._errors.setdefault(sid, (kind, info))

    def end(self, why: str) -> None:
        with self._cv:
            self.ended = why
            self._cv.notify_all()

    def error(self, sid: int) -> tuple[str, Any] | None:
        """``("error", (errno, strerror))``, ``("failed", text)``, ``("ended", why)`` or ``None``."""
        e = self._errors.get(sid)
        if e is None and self.ended is not None:
            return ("ended", self.ended)
        return e

    def wait_closed(self, sid: int) -> Any:
        with self._cv:
            while sid not in self._closed and self.ended is None:
                self._cv.wait()
            if sid in self._closed:
                return self._closed.pop(sid)
            return ("ended", self.ended)


class _Channel:
    """What both channels share: stream ids, the scenes the writer holds, the replies."""

    def __init__(self) -> None:
        self.pid = os.getpid()
        self.replies = _Replies()
        self._ids = iter(range(1, 1 << 62))
        self._scenes: collections.OrderedDict[int, None] = collections.OrderedDict()
        self._order = threading.Lock()  # messages leave in the order they were sent
        self.open_streams: set[int] = set()  # opened, not closed yet

    alive = True

    def new_stream(self) -> int:
        with self._order:
            return next(self._ids)

    def send(self, method: str, *args: Any) -> None:
        with self._order:
            if method == "open":
                self.open_streams.add(args[0])
            self._put(method, args)

    def begin(self, sid: int, root: str, key: int, scene: Any, meta: dict[str, Any]) -> None:
        """A root's ``begin``, preceded by the world's drawing unless the writer holds it (both sides keep the
        last :data:`SCENES_KEPT`, in the same order)."""
        with self._order:
            if key in self._scenes:
                self._scenes.move_to_end(key)
            else:
                self._scenes[key] = None
                while len(self._scenes) > SCENES_KEPT:
                    self._scenes.popitem(last=False)
                self._put("scene", (key, scene))
            self._put("begin", (sid, root, key, meta))

    def error(self, sid: int) -> tuple[str, Any] | None:
        return self.replies.error(sid)

    def close(self, sid: int, remove: bool = False) -> Any:
        """Finish stream ``sid``'s file and wait for it: ``None``, or what went wrong (see :meth:`_Replies.error`)."""
        self.send("close", sid, remove)
        try:
            return self.replies.wait_closed(sid)
        finally:
            self.open_streams.discard(sid)

    def _put(self, method: str, args: tuple) -> None:
        raise NotImplementedError


class InlineChannel(_Channel):
    """The writer in this process: each message is handled when it is sent."""

    def __init__(self) -> None:
        super().__init__()
        from ebapf_sim.recording.writer import Writer

        self.writer = Writer(self.replies.put)

    def _put(self, method: str, args: tuple) -> None:
        getattr(self.writer, method)(*args)


class ProcessChannel(_Channel):
    """A writer process (``python -P -m ebapf_sim.recording.serve``), fed by a thread of this process."""

    def __init__(self) -> None:
        super().__init__()
        here = str(Path(__file__).resolve().parents[2])  # the directory holding this ebapf_sim
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join([here, *filter(None, [env.get("PYTHONPATH")])])
        # -P: not the current directory first on the writer's path, so an ebapf_sim found there (another checkout)
        # cannot stand in for this one
        self.proc = subprocess.Popen([sys.executable, "-P", "-m", "ebapf_sim.recording.serve"], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, bufsize=0, close_fds=True, start_new_session=True,
                                     env=env)
        self._out, self._in = self.proc.stdin.fileno(), self.proc.stdout.fileno()
        with contextlib.suppress(OSError, AttributeError):  # room for a batch or two while the writer is busy
            import fcntl

            fcntl.fcntl(self._out, fcntl.F_SETPIPE_SZ, _PIPE_BYTES)
        self._queue: collections.deque[tuple[bytes, list, int] | None] = collections.deque()  # data, buffers, bytes
        self._cv = threading.Condition()
        self._pending = 0
        self._sender = threading.Thread(target=self._send_loop, name="rrd-writer-feed", daemon=True)
        self._reader = threading.Thread(target=self._read_loop, name="rrd-writer-replies", daemon=True)
        self._sender.start()
        self._reader.start()
        atexit.register(self.shutdown)

    @property
    def alive(self) -> bool:
        return self.replies.ended is None

    def _put(self, method: str, args: tuple) -> None:
        data, raw = pickled(method, args)
        size = len(data) + sum(b.nbytes for b in raw)
        with self._cv:
            while self._pending > PENDING_MAX and self.replies.ended is None:
                self._cv.wait()
            self._queue.append((data, raw, size))
            self._pending += size
            self._cv.notify_all()

    def _send_loop(self) -> None:
        try:
            while True:
                with self._cv:
                    while not self._queue:
                        self._cv.wait()
                    message = self._queue.popleft()
                if message is None:
                    break
                data, raw, size = message
                write_frame(self._out, data, raw)
                with self._cv:
                    self._pending -= size
                    self._cv.notify_all()
        except OSError:  # the writer has gone: the reader says why
            pass
        finally:
            with contextlib.suppress(OSError):
                self.proc.stdin.close()

    def _read_loop(self) -> None:
        try:
            while (frame := read_frame(self._in)) is not None:
                self.replies.put(*pickle.loads(frame[0], buffers=frame[1]))
        except (OSError, EOFError, pickle.UnpicklingError):
            pass
        status = self.proc.wait()
        with contextlib.suppress(OSError):
            self.proc.stdout.close()
        self.replies.end(f"the recording's writer process ended (exit status {status})")
        with self._cv:
            self._cv.notify_all()

    def shutdown(self, timeout: float = 30.0) -> None:
        """End the writer once it has written what it was given (at exit). With a file still open (a recorder
        never closed) wait until the writer has finished it; otherwise there is nothing to wait for."""
        if os.getpid() != self.pid:  # a forked child's copy: the writer is its parent's
            return
        with self._cv:
            self._queue.append(None)
            self._cv.notify_all()
        if not self.open_streams:
            return
        with contextlib.suppress(subprocess.TimeoutExpired):
            self.proc.wait(timeout)
        self._reader.join(timeout)


def pickled(method: str, args: tuple) -> tuple[bytes, list[memoryview]]:
    """A message as the writer process gets it: its pickle (protocol 5) and its out-of-band buffers (the arrays'
    own memory, not copied)."""
    buffers: list[pickle.PickleBuffer] = []
    data = pickle.dumps((method, args), protocol=5, buffer_callback=buffers.append)
    return data, [b.raw() for b in buffers]


def write_frame(fd: int, data: bytes, buffers: list | tuple = ()) -> None:
    """A pickle's ``data`` and its out-of-band ``buffers`` (contiguous bytes-like objects, see
    :class:`pickle.PickleBuffer`), preceded by their lengths: ``<QI>`` (the data's, how many buffers), one ``<Q>``
    per buffer, the data, the buffers (written from their own memory: one ``writev`` while the pipe takes it)."""
    lengths = [memoryview(b).nbytes for b in buffers]
    head = _HEADER.pack(len(data), len(lengths)) + struct.pack(f"<{len(lengths)}Q", *lengths)
    write_all_of(fd, [head, data, *buffers])


def read_frame(fd: int) -> tuple[bytearray, list[bytearray]] | None:
    """The next framed message, ``(data, buffers)`` (``pickle.loads(data, buffers=buffers)``), or ``None`` at the
    end of the input. Each buffer is read into memory of its own: aligned, as arrays handed to arrow must be."""
    head = _read_exactly(fd, _HEADER.size)
    if head is None:
        return None
    n, k = _HEADER.unpack(head)
    lengths = struct.unpack(f"<{k}Q", _read_inside(fd, 8 * k))
    data = _read_inside(fd, n)
    return data, [_read_inside(fd, m) for m in lengths]


def _read_inside(fd: int, n: int) -> bytearray:
    """``n`` bytes of a message already begun (:class:`EOFError` if the input ends before them)."""
    if not n:
        return bytearray()
    data = _read_exactly(fd, n)
    if data is None:
        raise EOFError("the input ended inside a message")
    return data


def _read_exactly(fd: int, n: int) -> bytearray | None:
    """``n`` bytes, or ``None`` when the input ends before the first (:class:`EOFError` inside them)."""
    buf = bytearray(n)
    view = memoryview(buf)
    got = 0
    while got < n:
        k = os.readv(fd, [view[got:]])
        if k == 0:
            if got == 0:
                return None
            raise EOFError("the input ended inside a message")
        got += k
    return buf
