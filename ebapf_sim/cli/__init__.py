"""The ``ebapf`` command line: one module per command (group), each parses its input, calls the
library and prints; :mod:`ebapf_sim.cli.common` holds what they share. The commands are registered
here, explicitly."""

from __future__ import annotations

import typer

from ebapf_sim.cli import bench, compare, controllers, run, view, worlds

app = typer.Typer(help="Simulate APF and EB-APF navigation in polygonal worlds, record it, benchmark it.",
                  no_args_is_help=True, add_completion=False, pretty_exceptions_enable=False)
app.command("run")(run.run)
app.command("compare")(compare.compare)
app.command("bench")(bench.bench_cmd)
app.command("controllers")(controllers.controllers)
app.command("view")(view.view)
app.add_typer(worlds.app, name="worlds")

__all__ = ["app"]
