"""Controllers by name, and parameter parsing for ``--set key=value``."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from typing import Any, TypeVar, overload

from ebapf_sim.validate import did_you_mean

_REGISTRY: dict[str, type] = {}

C = TypeVar("C", bound=type)


class ParamError(ValueError):
    """A bad controller name, parameter name or value. ``str()`` is one line for the user."""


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
    """The named controller's parameters with ``overrides`` (strings or values) applied and validated."""
    cls = controller_class(name)
    flds = {f.name: f for f in dataclasses.fields(cls.Params)}
    kwargs = {}
    for key, raw in (overrides or {}).items():
        if key not in flds:
            raise ParamError(f"{key}: unknown parameter for controller {name!r}{did_you_mean(key, flds)}")
        kwargs[key] = _coerce(flds[key], raw, name)
    try:
        return cls.Params(**kwargs)
    except ValueError as exc:
        raise ParamError(str(exc)) from None


def make_controller(name: str, overrides: Mapping[str, Any] | None = None):
    """Build a controller by name with parameter overrides."""
    return controller_class(name)(make_params(name, overrides))

