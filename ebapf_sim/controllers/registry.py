"""Controllers by name, and parameter parsing for ``--set key=value``."""

from __future__ import annotations

import dataclasses
import difflib
from collections.abc import Callable, Iterable, Mapping
from typing import Any, TypeVar, overload

from ebapf_sim.limits import LIMITS, check
from ebapf_sim.validate import did_you_mean

_REGISTRY: dict[str, type] = {}

C = TypeVar("C", bound=type)


PARAM_ALIASES: dict[str, str] = {
    "dt": "dt_s", "cell": "cell_m",
    "q": "q_n", "d_max": "d_max_m", "rho0": "rho0_m", "rho_min": "rho_min_m",
    "v": "v_mps", "f_sat": "f_sat_n",
    "R": "source_offset_m", "source_rho0": "source_rho0_m", "source_fmax": "source_fmax_n",
    "walk_force": "walk_force_n",
}
"""Accepted alias -> canonical parameter name (the paper's letters and the names without a unit).

Wherever a user gives parameters (``--set``, ``--grid``, a world's ``[controller]`` table,
``Episode(params=...)``, the gym env and policy) an alias stands for its canonical name; what the
program prints or records uses the canonical names only.
"""


class ParamError(ValueError):
    """A bad controller name, parameter name or value. ``str()`` is one line for the user."""


def canonical_name(key: str) -> str:
    """The canonical parameter name for ``key`` (``key`` itself unless it is an alias)."""
    return PARAM_ALIASES.get(key, key)


def canonical_params(overrides: Mapping[str, Any] | None) -> dict[str, Any]:
    """``overrides`` with every alias replaced by its canonical name, in the given order.

    Raises :class:`ParamError` naming both when an alias and its canonical name (or two aliases of
    one name) are both given.
    """
    out: dict[str, Any] = {}
    given: dict[str, str] = {}
    for key, value in (overrides or {}).items():
        name = canonical_name(key)
        if name in given:
            raise ParamError(f"{given[name]}, {key}: both set {name}; give one of them")
        given[name] = key
        out[name] = value
    return out


def param_hint(key: str, names: Iterable[str]) -> str:
    """A "did you mean" hint for an unknown parameter ``key`` among the canonical ``names``.

    Their aliases count as choices too; the hint names the canonical parameter:
    ``param_hint("rh0", ["rho0_m"]) == " (did you mean 'rho0_m'?)"``.
    """
    names = list(names)
    have = set(names)
    choices = names + [alias for alias, name in PARAM_ALIASES.items() if name in have]
    close = difflib.get_close_matches(key, choices, n=1)  # as validate.did_you_mean, which it words alike
    return f" (did you mean {canonical_name(close[0])!r}?)" if close else ""


@overload
def register(name: str) -> Callable[[C], C]: ...


@overload
def register(name: str, cls: C) -> C: ...


def register(name: str, cls: type | None = None):
    """Register a controller class under ``name``; a name already taken raises ``ValueError``.

    Used as a class decorator, ``@register("apf")``, or called, ``register("apf", ApfController)``;
    both return the class. The class needs a ``Params`` frozen dataclass and the
    :class:`~ebapf_sim.types.Controller` methods.
    """
    def add(c: C) -> C:
        if name in _REGISTRY:
            raise ValueError(f"controller {name!r} is already registered")
        _REGISTRY[name] = c
        return c

    return add if cls is None else add(cls)


def controller_names() -> list[str]:
    """Registered controller names, in registration order."""
    return list(_REGISTRY)


def controller_class(name: str) -> type:
    """The class registered as ``name`` (``ParamError`` with a suggestion if there is none)."""
    try:
        return _REGISTRY[name]
    except KeyError:
        raise ParamError(f"unknown controller {name!r}{did_you_mean(name, _REGISTRY)}; "
                         f"choose from {', '.join(_REGISTRY)}") from None


def param_names(cls: type) -> tuple[str, ...]:
    """Field names of a parameter dataclass (a controller's ``Params``, ``SimParams``), in order."""
    return tuple(f.name for f in dataclasses.fields(cls))


def _coerce(field: dataclasses.Field, raw: Any, cname: str) -> Any:
    typ = field.type if isinstance(field.type, str) else getattr(field.type, "__name__", str(field.type))
    if not isinstance(raw, str):
        if typ == "float" and isinstance(raw, int | float) and not isinstance(raw, bool):
            return float(raw)
        if typ == "int" and isinstance(raw, int) and not isinstance(raw, bool):
            return raw
        if typ == "bool" and isinstance(raw, bool):
            return raw
        raise ParamError(f"{field.name}: expected {typ} for controller {cname!r}, got {raw!r}")
    try:
        if typ == "float":
            return float(raw)
        if typ == "int":
            return int(raw)
        if typ == "bool":
            if raw.lower() in ("1", "true", "yes", "on"):
                return True
            if raw.lower() in ("0", "false", "no", "off"):
                return False
            raise ValueError(raw)
    except ValueError:
        raise ParamError(f"{field.name}: expected {typ}, got {raw!r}") from None
    return raw


def make_params(name: str, overrides: Mapping[str, Any] | None = None):
    """The named controller's parameters with ``overrides`` (strings or values) applied and validated.

    Keys are canonical names or their :data:`PARAM_ALIASES`; every number given must lie in its
    documented range (:data:`ebapf_sim.limits.LIMITS`).
    """
    cls = controller_class(name)
    flds = {f.name: f for f in dataclasses.fields(cls.Params)}
    given = list(overrides or {})
    kwargs = {}
    for key, (canon, raw) in zip(given, canonical_params(overrides).items(), strict=True):
        if canon not in flds:
            raise ParamError(f"{key}: unknown parameter for controller {name!r}"
                             f"{param_hint(key, flds)}")
        kwargs[canon] = _coerce(flds[canon], raw, name)
    try:
        params = cls.Params(**kwargs)
        for key in kwargs:  # after the dataclass's own checks, whose messages say what a value must be
            if key in LIMITS:
                check(key, getattr(params, key))
    except ValueError as exc:
        raise ParamError(str(exc)) from None
    return params


def make_controller(name: str, overrides: Mapping[str, Any] | None = None):
    """Build a controller by name with parameter overrides."""
    return controller_class(name)(make_params(name, overrides))

