from pathlib import Path

import pytest

from ebapf_sim.world import load_world, world_from_dict

ROOT = Path(__file__).resolve().parent.parent
WORLDS = ROOT / "worlds"


@pytest.fixture
def world_of():
    """Load a world from worlds/ by file stem."""
    return lambda stem: load_world(WORLDS / f"{stem}.toml")


def box_world(obstacles=(), *, start=(1.0, 1.0), goal=(9.0, 9.0), size=10.0, **sensor):
    data = {"name": "box", "bounds": [0.0, 0.0, size, size], "robot": {"start": list(start)},
            "goal": {"position": list(goal)}, "obstacles": [{"polygon": [list(p) for p in o]} for o in obstacles]}
    if sensor:
        data["sensor"] = sensor
    return world_from_dict(data)
