"""``ebapf controllers``: the registered controllers and their parameters."""

from __future__ import annotations

from rich.table import Table

from ebapf_sim.cli.common import fmt, print_table
from ebapf_sim.controllers import PARAM_ALIASES, controller_class, controller_names, param_names


def controllers() -> None:
    """List the registered controllers and their parameters with defaults (and the alias each accepts)."""
    from ebapf_sim.params import SimParams

    table = Table("controller", "parameter", "default", "alias", title="controllers (set with --set KEY=VALUE)")
    alias = {name: a for a, name in PARAM_ALIASES.items()}
    rows = [("(all)", SimParams())] + [(name, controller_class(name).Params()) for name in controller_names()]
    for name, defaults in rows:
        for key in param_names(type(defaults)):
            table.add_row(name, key, fmt(getattr(defaults, key)), alias.get(key, ""))
    print_table(table)
