"""Checks shared by the parameter dataclasses (one message style everywhere)."""

from __future__ import annotations

import math


def require_positive(params: object, names: tuple[str, ...]) -> None:
    """Raise ``ValueError("NAME: must be a finite number > 0 (got X)")`` for the first bad field."""
    for name in names:
        v = getattr(params, name)
        if isinstance(v, bool) or not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
            raise ValueError(f"{name}: must be a finite number > 0 (got {v!r})")


def require_nonnegative(params: object, names: tuple[str, ...]) -> None:
    """Raise ``ValueError("NAME: must be a finite number >= 0 (got X)")`` for the first bad field."""
    for name in names:
        v = getattr(params, name)
        if isinstance(v, bool) or not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
            raise ValueError(f"{name}: must be a finite number >= 0 (got {v!r})")
