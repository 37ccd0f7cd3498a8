"""Seeded MovingAI-format maps: deterministic, one connected free region, the format's text."""

import numpy as np
import pytest
from scipy import ndimage

from ebapf_sim.mapgen import KINDS, generate, to_movingai


@pytest.mark.parametrize("kind", KINDS)
def test_maps_are_seeded_and_connected(kind):
    a, b, c = generate(kind, 7), generate(kind, 7), generate(kind, 8)
    assert a.shape == (64, 64) and a.dtype == bool
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    _, n = ndimage.label(~a)
    assert n == 1 and 0.03 < a.mean() < 0.7


def test_rooms_have_one_cell_doors_and_mazes_their_corridor_width():
    rooms = generate("room", 3)
    assert rooms[::8, :].sum() + rooms[:, ::8].sum() > 0.8 * 2 * 8 * 64  # walls every 8 cells, mostly closed
    wall = rooms[8, 1:8]  # the wall under the top-left room: closed but for at most one door cell
    assert wall.sum() >= 6
    maze = generate("maze", 3)
    assert not maze[1:5, 1:5].any() and maze[0, :].all()  # a 4-cell corridor cell inside a closed border


def test_movingai_text():
    m = np.array([[True, False], [False, False]])
    assert to_movingai(m) == "type octile\nheight 2\nwidth 2\nmap\n@.\n..\n"
    with pytest.raises(ValueError, match="kind"):
        generate("castle", 0)
