"""Archetypes logged again and again with only a few fields changing: build them once, convert only the changes.

rerun's archetype constructors convert and validate every field on every call (0.2-0.6 ms each on the
2-core VM, most of the cost of logging a field image, an event or the sources); the conversion of one
field by its own component batch class costs 15-60 us. A :class:`Template` keeps an archetype's
component batches and :meth:`Template.batches` returns them with the named fields converted anew by the
same batch classes the archetype uses, so the logged components (descriptors and arrow data) are exactly
those of the archetype built from scratch: the same chunks, the same file.
"""

from __future__ import annotations

from typing import Any

import rerun as rr

__all__ = ["Template"]


class Template:
    """One archetype's component batches, with fields replaced on demand.

    Example:
        >>> t = Template(rr.TextLog("", level=rr.TextLogLevel.INFO))          # doctest: +SKIP
        >>> stream.log("/events", t.batches(text="contact at (1.00, 2.00)"))  # doctest: +SKIP

    Args:
        archetype: a fully built archetype; every field :meth:`batches` replaces must be set in it
            (its value there is only a placeholder).
    """

    def __init__(self, archetype: Any):
        self._batches = list(archetype.as_component_batches())
        self._slot: dict[str, tuple[int, type, Any]] = {}
        for i, b in enumerate(self._batches):
            descr = b.component_descriptor()
            field = descr.component.rsplit(":", 1)[-1]
            self._slot[field] = (i, type(getattr(archetype, field)), descr)

    def batches(self, **fields: Any) -> list[rr.DescribedComponentBatch]:
        """The component batches with ``fields`` (archetype field name -> native value) converted anew."""
        out = list(self._batches)
        for name, value in fields.items():
            i, cls, descr = self._slot[name]
            out[i] = rr.DescribedComponentBatch(cls(value), descr)
        return out
