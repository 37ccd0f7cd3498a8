"""``ebapf view``: open a recording in the Rerun viewer, or serve the web viewer."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path
from typing import Annotated

import typer

from ebapf_sim.cli.common import err, fail, interrupted
from ebapf_sim.recording.recorder import RRD_MAGIC


def view(rrd: Annotated[Path, typer.Argument(help="A .rrd recording.")],
         web: Annotated[bool, typer.Option(help="Serve the web viewer on 127.0.0.1 instead.")] = False) -> None:
    """Open a recording in the Rerun viewer (or serve it to a browser)."""
    if rrd.is_dir():
        raise fail(f"{rrd}: is a directory, not a recording")
    if not rrd.is_file():
        raise fail(f"{rrd}: no such recording" if not rrd.exists() else f"{rrd}: not a file, not a recording")
    try:
        with rrd.open("rb") as f:
            head = f.read(len(RRD_MAGIC))
    except OSError as exc:
        raise fail(f"{rrd}: cannot read ({exc.strerror or exc})") from None
    if not head:
        raise fail(f"{rrd}: empty file, not a recording")
    if head != RRD_MAGIC:
        raise fail(f"{rrd}: not a Rerun recording (an .rrd file starts with {RRD_MAGIC.decode()!r})")
    exe = shutil.which("rerun")
    if exe is None:
        raise fail("the `rerun` viewer is not on PATH (pip install rerun-sdk)")
    headless = not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    if web or headless:
        if headless and not web:
            err.print("no display: serving the web viewer on 127.0.0.1 instead "
                      "(or copy the file to a machine with a display and run `rerun FILE.rrd`)")
        cmd = [exe, "--serve-web", "--bind", "127.0.0.1", str(rrd)]
        err.print("open the URL printed below in a browser (Ctrl-C stops the server)")
    else:
        cmd = [exe, str(rrd)]
    try:
        raise typer.Exit(subprocess.call(cmd))
    except KeyboardInterrupt:
        raise interrupted() from None
