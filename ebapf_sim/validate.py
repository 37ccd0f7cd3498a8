"""Checks shared by the parameter dataclasses and the input parsers (one message style everywhere)."""

from __future__ import annotations

import difflib
import math
from collections.abc import Iterable


def did_you_mean(word: str, choices: Iterable[str]) -> str:
    """A hint for a misspelt ``word``: ``" (did you mean 'CLOSEST'?)"``, or ``""`` if nothing is close.

    The hint starts with a space so it can be appended to a message as is:
    ``f"unknown key {word!r}{did_you_mean(word, allowed)}"``.
    """
    close = difflib.get_close_matches(word, list(choices), n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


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
