"""Golden episodes: fixed-seed runs, recorded, read back from the .rrd, compared with tests/goldens/.

Regenerate after an intended behaviour change with ``python tools/update_goldens.py`` (it prints
what changed). A golden holds the trajectory every :data:`SAMPLE_EVERY` steps (rounded to 1e-6 m),
the event list ``(step, kind)`` and the outcome counts, all read back from the recording, so a
golden test exercises the simulation and the recorder together.
"""

from __future__ import annotations

import difflib
import json
import pathlib
from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest

from ebapf_sim.episode import run_episode
from ebapf_sim.recording import RerunRecorder, read_recording
from ebapf_sim.world import load_world

ROOT = pathlib.Path(__file__).resolve().parent.parent
GOLDEN_DIR = pathlib.Path(__file__).resolve().parent / "goldens"
SAMPLE_EVERY = 25
POSITION_TOL_M = 1e-6


@dataclass(frozen=True)
class Case:
    """One golden episode."""

    world: str  # file stem in worlds/
    controller: str
    seed: int = 0

    @property
    def world_path(self) -> pathlib.Path:
        return ROOT / "worlds" / f"{self.world}.toml"

    @property
    def golden_path(self) -> pathlib.Path:
        return GOLDEN_DIR / f"{self.world}_{self.controller}_seed{self.seed}.json"

    @property
    def id(self) -> str:
        return self.golden_path.stem


CASES = (
    Case("paper_collinear", "ebapf"),
    Case("paper_wall_gap", "ebapf"),
    Case("paper_wall_gap", "apf"),
    Case("paper_complex", "ebapf"),
    Case("u_trap", "ebapf"),
    Case("pillars_narrow", "ebapf"),
)


def record_case(case: Case, rrd_path: pathlib.Path) -> dict[str, Any]:
    """Run ``case`` recorded to ``rrd_path`` and build its golden from the recording read back."""
    world = load_world(case.world_path)
    result = run_episode(world, case.controller, seed=case.seed, recorder=RerunRecorder(rrd_path),
                         compute_optimal=False)
    data = read_recording(rrd_path)
    keep = (data.steps % SAMPLE_EVERY == 0) | (data.steps == data.steps[-1])
    trajectory = [[int(s), round(float(x), 6), round(float(y), 6)]
                  for s, (x, y) in zip(data.steps[keep], data.positions[keep], strict=True)]
    res = data.properties["result"]
    return {
        "world": case.world, "controller": case.controller, "seed": case.seed, "sample_every": SAMPLE_EVERY,
        "counts": {"steps": int(res["steps"]), "equilibria": int(res["equilibria"]),
                   "sources": int(res["sources_injected"]), "collisions": int(res["collisions"]),
                   "reached_goal": bool(res["reached_goal"]), "outcome": str(res["outcome"])},
        "events": [[int(e["step"]), str(e["kind"])] for e in data.events],
        "trajectory": trajectory,
        "_check": {"result_steps": result.steps},
    }


def diff_golden(old: dict[str, Any], new: dict[str, Any]) -> list[str]:
    """Readable differences between two goldens (empty when they agree within tolerance)."""
    out = []
    for key in sorted(set(old["counts"]) | set(new["counts"])):
        a, b = old["counts"].get(key), new["counts"].get(key)
        if a != b:
            out.append(f"counts.{key}: {a} -> {b}")
    out += _trajectory_diff(old["trajectory"], new["trajectory"])
    if old["events"] != new["events"]:
        lines = difflib.unified_diff([f"{s:6d} {k}" for s, k in old["events"]],
                                     [f"{s:6d} {k}" for s, k in new["events"]],
                                     "golden events", "new events", lineterm="", n=1)
        out.append("events differ:\n" + "\n".join(lines))
    return out


def _trajectory_diff(old: list[list[float]], new: list[list[float]]) -> list[str]:
    a, b = {int(s): (x, y) for s, x, y in old}, {int(s): (x, y) for s, x, y in new}
    for step in sorted(set(a) & set(b)):
        d = float(np.hypot(a[step][0] - b[step][0], a[step][1] - b[step][1]))
        if d > POSITION_TOL_M + 1e-9:
            return [f"trajectory diverges first at step {step}: golden ({a[step][0]:.6f}, {a[step][1]:.6f}) "
                    f"vs now ({b[step][0]:.6f}, {b[step][1]:.6f}), {d:.3g} m apart"]
    if set(a) != set(b):
        return [f"trajectory samples differ: golden has {len(a)} (last step {max(a)}), "
                f"now {len(b)} (last step {max(b)})"]
    return []


def load_golden(case: Case) -> dict[str, Any]:
    return json.loads(case.golden_path.read_text())


@pytest.mark.parametrize("case", CASES, ids=lambda c: c.id)
def test_golden(case: Case, tmp_path: pathlib.Path) -> None:
    if not case.world_path.exists():
        pytest.skip(f"{case.world_path.name} does not exist")
    if not case.golden_path.exists():
        pytest.skip(f"no golden {case.golden_path.name}: run tools/update_goldens.py")
    new = record_case(case, tmp_path / "golden.rrd")
    assert new["_check"]["result_steps"] == new["counts"]["steps"]
    problems = diff_golden(load_golden(case), new)
    assert not problems, f"{case.id} changed (intended? run tools/update_goldens.py):\n" + "\n".join(problems)


def test_goldens_are_small() -> None:
    total = sum(p.stat().st_size for p in GOLDEN_DIR.glob("*.json"))
    assert total < 200_000


def test_diff_golden_reports_the_first_divergence_and_event_changes() -> None:
    old = {"counts": {"steps": 50}, "events": [[10, "equilibrium"], [50, "goal_reached"]],
           "trajectory": [[0, 1.0, 1.0], [25, 2.0, 2.0], [50, 3.0, 3.0]]}
    new = {"counts": {"steps": 51}, "events": [[10, "equilibrium"], [51, "goal_reached"]],
           "trajectory": [[0, 1.0, 1.0], [25, 2.0, 2.00001], [50, 3.1, 3.0]]}
    problems = diff_golden(old, new)
    assert problems[0] == "counts.steps: 50 -> 51"
    assert "first at step 25" in problems[1]
    assert "-    50 goal_reached" in problems[2] and "+    51 goal_reached" in problems[2]
    assert diff_golden(old, old) == []
