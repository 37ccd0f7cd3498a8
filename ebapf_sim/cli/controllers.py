"""``ebapf controllers``: the registered controllers and their parameters."""

from __future__ import annotations

from rich.table import Table

from ebapf_sim.cli.common import fmt, out
from ebapf_sim.controllers import controller_class, controller_names, param_names


def controllers() -> None:
    """List the registered controllers and their parameters with defaults."""
    from ebapf_sim.params import SimParams

    table = Table("controller", "parameter", "default", title="controllers (set with --set KEY=VALUE)")
    rows = [("(all)", SimParams())] + [(name, controller_class(name).Params()) for name in controller_names()]
    for name, defaults in rows:
        for key in param_names(type(defaults)):
            table.add_row(name, key, fmt(getattr(defaults, key)))
    out.print(table)
