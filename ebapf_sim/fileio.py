"""Checks on output files, made before anything is written (so a bad path fails before the work starts)."""

from __future__ import annotations

import os
from pathlib import Path


class UnwritablePathError(ValueError):
    """A file that cannot be created or overwritten; the message is one line that names the path."""


def check_writable(path: str | os.PathLike) -> Path:
    """Check, without writing anything, that a file can be created or overwritten at ``path``.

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
    if p.exists() and not os.access(p, os.W_OK):
        raise UnwritablePathError(f"{p}: file is not writable")
    return p
