"""Controllers by name, and parameter parsing for ``--set key=value``."""

from __future__ import annotations

import dataclasses
import difflib
from collections.abc import Mapping
from typing import Any

from ebapf_sim.controllers.apf import ApfController
from ebapf_sim.controllers.ebapf import EbapfController

_REGISTRY: dict[str, type] = {}


class ParamError(ValueError):
    """A bad controller name, parameter name or value. ``str()`` is one line for the user."""


def register(name: str, cls: type) -> None:
    """Register a controller class (it needs a ``Params`` frozen dataclass and the Controller methods)."""
    if name in _REGISTRY:
        raise ValueError(f"controller {name!r} is already registered")
    _REGISTRY[name] = cls


def controller_names() -> list[str]:
    return list(_REGISTRY)


def controller_class(name: str) -> type:
    try:
        return _REGISTRY[name]
    except KeyError:
        close = difflib.get_close_matches(name, _REGISTRY, n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise ParamError(f"unknown controller {name!r}{hint}; choose from {', '.join(_REGISTRY)}") from None


def _coerce(field: dataclasses.Field, raw: Any, cname: str) -> Any:
    typ = field.type if isinstance(field.type, str) else getattr(field.type, "__name__", str(field.type))
    if not isinstance(raw, str):
        if typ == "float" and isinstance(raw, int | float) and not isinstance(raw, bool):
            return float(raw)
        if typ == "int" and isinstance(raw, int) and not isinstance(raw, bool):
            return raw
        if typ == "str" and isinstance(raw, str):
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
            close = difflib.get_close_matches(key, flds, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise ParamError(f"{key}: unknown parameter for controller {name!r}{hint}")
        kwargs[key] = _coerce(flds[key], raw, name)
    try:
        return cls.Params(**kwargs)
    except ValueError as exc:
        raise ParamError(str(exc)) from None


def make_controller(name: str, overrides: Mapping[str, Any] | None = None):
    """Build a controller by name with parameter overrides."""
    return controller_class(name)(make_params(name, overrides))


register("apf", ApfController)
register("ebapf", EbapfController)

from ebapf_sim.controllers.baselines import RandomWalkController, VirtualTargetController  # noqa: E402

register("random_walk", RandomWalkController)
register("virtual_target", VirtualTargetController)
