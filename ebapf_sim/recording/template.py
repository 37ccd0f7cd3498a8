"""Archetypes logged again and again with only a few fields changing: build them once, convert only the changes.

rerun's archetype constructors convert and validate every field on every call (0.2-0.6 ms each on the
2-core VM, most of the cost of logging a field image, an event or the sources); the conversion of one
field by its own component batch class costs 15-60 us. A :class:`Template` keeps an archetype's
component batches and :meth:`Template.batches` returns them with the named fields converted anew by the
same batch classes the archetype uses, so the logged components (descriptors and arrow data) are exactly
those of the archetype built from scratch. :meth:`Template.columns` does the same for many rows at once
(``send_columns``): each row holds exactly what :meth:`Template.batches` would have logged for it.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pyarrow as pa
import rerun as rr

from ebapf_sim.recording.columns import Column, offsets_of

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

    def columns(self, rows: int, **fields: Any) -> list[Column]:
        """The archetype's components as ``send_columns`` columns of ``rows`` rows.

        Each of ``fields`` (archetype field name -> the values of all rows, one instance per row, or
        ``(values, lengths)`` with the instances of row ``i`` the next ``lengths[i]`` values) is converted
        once by its batch class, unless it is an arrow array already (the array that class gives: see
        :mod:`~ebapf_sim.recording.columns`); every other component is the template's own, repeated on every row.
        """
        out = []
        for b in self._batches:
            descr = b.component_descriptor()
            name = descr.component.rsplit(":", 1)[-1]
            if name in fields:
                value = fields[name]
                values, lengths = value if isinstance(value, tuple) else (value, None)
                array = values if isinstance(values, pa.Array) else self._slot[name][1](values).as_arrow_array()
                out.append(Column(descr, pa.ListArray.from_arrays(offsets_of(len(array), lengths), array)))
            else:
                out.append(_repeated(descr, b.as_arrow_array(), rows))
        return out


def _repeated(descr: Any, array: pa.Array, rows: int) -> Column:
    """A component of ``len(array)`` instances, the same on each of ``rows`` rows."""
    m = len(array)  # concat_arrays, not take: take would import pyarrow.compute (40 ms, once per process)
    return Column(descr, pa.ListArray.from_arrays(offsets_of(rows * m, np.full(rows, m)),
                                                  pa.concat_arrays([array] * rows)))
