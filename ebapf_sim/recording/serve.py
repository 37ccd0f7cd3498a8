"""The writer process: ``python -m ebapf_sim.recording.serve`` (started by
:class:`~ebapf_sim.recording.channel.ProcessChannel`; not a command for people).

Reads framed, pickled messages ``(method, args)`` (their arrays out of band) on its standard input and calls the
:class:`~ebapf_sim.recording.writer.Writer`'s methods with them; writes the writer's reports, framed and
pickled ``(kind, sid, info)``, on its standard output (anything else printed goes to standard error). When
its input ends (the episode's process has exited, or was killed) it finishes every file still open and
exits. Ctrl-C is ignored: the episode's process decides when a recording ends.
"""

from __future__ import annotations

import contextlib
import os
import pickle
import signal
import sys
import threading
import traceback


def main() -> int:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    out = os.dup(1)
    os.dup2(2, 1)  # a stray print (rerun's, ours) cannot corrupt the replies
    sys.stdout = sys.stderr
    from ebapf_sim.recording.channel import read_frame, write_frame
    from ebapf_sim.recording.writer import Writer

    lock = threading.Lock()

    def report(kind: str, sid: int, info: object) -> None:
        data = pickle.dumps((kind, sid, info), protocol=5)
        with lock, contextlib.suppress(OSError):  # nobody listens any more: the files are finished all the same
            write_frame(out, data)

    writer = Writer(report)
    while True:
        try:
            frame = read_frame(0)
        except (EOFError, OSError):  # the sender died inside a message: the rest is lost, the files are kept
            frame = None
        if frame is None:
            break
        method, args = pickle.loads(frame[0], buffers=frame[1])
        try:
            getattr(writer, method)(*args)
        except Exception:  # a message the writer could not even route (the stream's own failures are its own)
            sid = args[0] if method != "scene" and args and isinstance(args[0], int) else -1
            report("failed", sid, traceback.format_exc())
    writer.close_all()
    return 0


if __name__ == "__main__":
    sys.exit(main())
