"""Where world files are found: a world given by name (``paper_wall_gap``) is ``NAME.toml`` in the
first of the worlds directories that has it.

The worlds directories, in search order (:func:`world_dirs`):

1. ``./worlds`` (the current directory's);
2. every directory in the ``EBAPF_WORLDS`` environment variable (separated by ``os.pathsep``,
   ``:`` on Linux and macOS);
3. the checkout's ``worlds/`` when the package runs from a source checkout (an editable install);
   a wheel does not ship the world files.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

from ebapf_sim.validate import did_you_mean
from ebapf_sim.world import WorldError

ENV_VAR = "EBAPF_WORLDS"
"""Environment variable naming extra worlds directories."""

_CHECKOUT = Path(__file__).resolve().parents[1]


def checkout_worlds() -> Path | None:
    """The source checkout's ``worlds/`` directory, or ``None`` when the package is not run from one."""
    d = _CHECKOUT / "worlds"
    return d if d.is_dir() and (_CHECKOUT / "pyproject.toml").is_file() else None


def world_dirs() -> list[Path]:
    """The existing worlds directories, in search order (see the module docstring)."""
    dirs = [Path.cwd() / "worlds"]
    dirs += [Path(p) for p in os.environ.get(ENV_VAR, "").split(os.pathsep) if p]
    repo = checkout_worlds()
    if repo is not None:
        dirs.append(repo)
    seen: set[Path] = set()
    result = []
    for d in dirs:
        if d.is_dir() and d.resolve() not in seen:
            seen.add(d.resolve())
            result.append(d)
    return result


def default_worlds_dir() -> Path:
    """The first worlds directory (where suites and ``ebapf worlds list`` look); ``./worlds`` if there is none."""
    dirs = world_dirs()
    return dirs[0] if dirs else Path.cwd() / "worlds"


def find_world(spec: str | Path, dirs: Sequence[Path] | None = None) -> Path:
    """The world file ``spec`` names: a path as given, or a bare name looked up in ``dirs``.

    ``spec`` is a path when that file exists or ``spec`` has a directory part; otherwise ``NAME.toml``
    is looked for in each of ``dirs`` (default: :func:`world_dirs`) in turn. A name found nowhere is
    still returned as a path when it has a file suffix (the loader then reports the missing file).

    Raises:
        WorldError: for a bare name found in no directory (with the closest name, if any).
    """
    p = Path(spec)
    if p.exists() or len(p.parts) > 1:
        return p
    dirs = world_dirs() if dirs is None else list(dirs)
    for d in dirs:
        cand = d / f"{spec}.toml"
        if cand.is_file():
            return cand
    if p.suffix:
        return p
    names = sorted({f.stem for d in dirs if d.is_dir() for f in d.glob("*.toml")})
    where = f"in {', '.join(str(d) for d in dirs)}" if dirs else f"(no worlds directory: ./worlds, ${ENV_VAR})"
    raise WorldError(str(spec), "file", f"no such file, and no world of that name {where}"
                                        f"{did_you_mean(str(spec), names)}")
