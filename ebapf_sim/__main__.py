"""``python -m ebapf_sim``: the same as the ``ebapf`` command."""

from ebapf_sim.cli import app

app()
