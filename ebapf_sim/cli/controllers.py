"""``ebapf controllers``: the registered controllers and their parameters."""

from __future__ import annotations

import dataclasses

from rich.table import Table

from ebapf_sim.cli.common import fmt, out
from ebapf_sim.controllers import controller_class, controller_names


def controllers() -> None:
    """List the registered controllers and their parameters with defaults."""
    from ebapf_sim.episode import SimParams

    table = Table("controller", "parameter", "default", title="controllers (set with --set KEY=VALUE)")
    for f in dataclasses.fields(SimParams):
        table.add_row("(all)", f.name, fmt(f.default))
    for name in controller_names():
        p = controller_class(name).Params()
        for f in dataclasses.fields(p):
            table.add_row(name, f.name, fmt(getattr(p, f.name)))
    out.print(table)
