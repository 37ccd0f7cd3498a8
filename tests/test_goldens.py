"""Golden episodes: fixed-seed runs, recorded, read back from the .rrd, compared with tests/goldens/.

Regenerate after an intended behaviour change with ``python tools/update_goldens.py`` (it prints
what changed). The cases, the recording and the comparison live in :mod:`ebapf_sim.testing`; a
golden holds the trajectory every ``SAMPLE_EVERY`` steps (rounded to 1e-6 m), the event list
``(step, kind)`` and the outcome counts, all read back from the recording, so a golden test
exercises the simulation and the recorder together. A missing world or golden is a failure.
"""

from __future__ import annotations

import pathlib

import pytest

from ebapf_sim.testing import CASES, GOLDEN_DIR, Case, diff_golden, load_golden, record_case


def test_every_case_has_its_world_and_its_golden() -> None:
    missing = [str(p) for c in CASES for p in (c.world_path, c.golden_path) if not p.exists()]
    assert not missing, "missing (run tools/update_goldens.py for a golden): " + ", ".join(missing)
    stored = {p.stem for p in GOLDEN_DIR.glob("*.json")}
    assert stored == {c.id for c in CASES}, f"goldens without a case: {sorted(stored - {c.id for c in CASES})}"


@pytest.mark.slow
@pytest.mark.parametrize("case", CASES, ids=lambda c: c.id)
def test_golden(case: Case, tmp_path: pathlib.Path) -> None:
    assert case.world_path.exists(), f"{case.world_path} does not exist"
    assert case.golden_path.exists(), f"no golden {case.golden_path.name}: run tools/update_goldens.py"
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
