"""The one way the package compiles a kernel: numba's ``njit``, cached on disk when it can be.

The kernels (the ray cast in :mod:`ebapf_sim.geometry`, the grid's hit marking and nearest-cell
search in :mod:`ebapf_sim.grid`) are compiled the first time they run and the machine code is
stored next to their module, in its ``__pycache__`` (numba's in-tree cache), or, when that directory
is not writable (a package installed by another user), in the user's cache directory
(``~/.cache/numba``; ``NUMBA_CACHE_DIR`` overrides both). Later processes load it instead of
compiling. When no cache directory is writable at all, the kernels are compiled in every process
instead (slower to start, the same results): numba would otherwise refuse to import the module.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numba

__all__ = ["njit"]


def njit(fn: Callable[..., Any]) -> Callable[..., Any]:
    """``numba.njit(cache=True, nogil=True)``, without the cache if no cache directory can be written."""
    try:
        return numba.njit(cache=True, nogil=True)(fn)
    except RuntimeError:  # "cannot cache function ...: no locator available"
        return numba.njit(cache=False, nogil=True)(fn)
