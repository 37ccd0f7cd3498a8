"""The ``ebapf`` command line: one module per command (group), each parses its input, calls the
library and prints; :mod:`ebapf_sim.cli.common` holds what they share. The commands are registered
here, explicitly."""

from __future__ import annotations

import sys
from typing import Any

from ebapf_sim import signals

if signals.started_as_cli() and any(a == "--record" or a.startswith("--record=") for a in sys.argv[1:]):
    # the recording's writer process starts now, and imports rerun while this one loads the simulation
    from ebapf_sim.recording.channel import channel

    channel()

import typer  # noqa: E402
from typer._click.exceptions import ClickException, NoArgsIsHelpError  # noqa: E402

from ebapf_sim.cli import bench, compare, controllers, run, view, worlds  # noqa: E402
from ebapf_sim.cli.common import interrupt_said  # noqa: E402
from ebapf_sim.signals import cli_exit  # noqa: E402


class _App(typer.Typer):
    """The ``ebapf`` app: as typer's, but a usage error (an unknown option, a value out of an option's
    range) is one line ``error: ...`` on stderr, exit 2, like every other bad input."""

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        if kwargs.get("standalone_mode", True) is False:
            return super().__call__(*args, **kwargs)
        try:
            self._main(*args, **kwargs)  # always ends with SystemExit
        except SystemExit as exc:
            cli_exit(exc.code)
        return None

    def _main(self, *args: Any, **kwargs: Any) -> None:
        interrupt_said(clear=True)
        try:
            code = super().__call__(*args, standalone_mode=False, **kwargs)
        except NoArgsIsHelpError as exc:  # the help has been printed
            sys.exit(exc.exit_code)
        except ClickException as exc:
            message = " ".join(exc.format_message().split())
            name = getattr(getattr(exc, "ctx", None), "command_path", None)
            hint = f" (see {name} --help)" if name else ""
            sys.stderr.write(f"error: {message}{hint}\n")
            sys.exit(exc.exit_code)
        except typer.Abort:
            sys.stderr.write("interrupted\n")
            sys.exit(130)
        # typer answers a Ctrl-C outside the commands' own handlers (while it loads, say) with a silent 130
        if code == signals.INTERRUPT_EXIT and not interrupt_said():
            sys.stderr.write("interrupted\n")
        sys.exit(code if isinstance(code, int) else 0)


app = _App(help="Simulate APF and EB-APF navigation in polygonal worlds, record it, benchmark it.",
                  no_args_is_help=True, add_completion=False, pretty_exceptions_enable=False)
app.command("run")(run.run)
app.command("compare")(compare.compare)
app.command("bench")(bench.bench_cmd)
app.command("controllers")(controllers.controllers)
app.command("view")(view.view)
app.add_typer(worlds.app, name="worlds")

__all__ = ["app"]
