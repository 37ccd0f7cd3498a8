"""Regenerate tests/goldens/*.json from fixed-seed recorded episodes, printing what changed.

Usage: python tools/update_goldens.py [--check] [CASE_ID ...]

Each case (see ``CASES`` in ebapf_sim/testing.py) is run with a RerunRecorder, the recording is
read back with ``read_recording``, and the golden is written from what was read. A case whose world
does not exist is an error (exit 2, nothing written). ``--check`` only prints the differences and
exits 1 if any.
"""

from __future__ import annotations

import json
import pathlib
import sys
import tempfile

from _args import ArgumentParser

from ebapf_sim.testing import CASES, GOLDEN_DIR, ROOT, diff_golden, load_golden, record_case


def main() -> int:
    ap = ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("cases", nargs="*", help="case ids (default: all), e.g. paper_wall_gap_ebapf_seed0")
    ap.add_argument("--check", action="store_true", help="do not write; exit 1 if a golden would change")
    args = ap.parse_args()
    known = {c.id: c for c in CASES}
    unknown = [c for c in args.cases if c not in known]
    if unknown:
        ap.error(f"unknown case(s): {', '.join(unknown)}; known: {', '.join(known)}")
    cases = [known[c] for c in args.cases] or CASES
    missing = [c for c in cases if not c.world_path.exists()]
    if missing:
        for c in missing:
            print(f"{c.world_path}: world of case {c.id} does not exist", file=sys.stderr)
        return 2
    if not args.check:
        GOLDEN_DIR.mkdir(parents=True, exist_ok=True)
    changed = 0
    with tempfile.TemporaryDirectory() as tmp:
        for case in cases:
            new = record_case(case, pathlib.Path(tmp) / f"{case.id}.rrd")
            new.pop("_check")
            c = new["counts"]
            summary = (f"{c['outcome']}, {c['steps']} steps, {c['equilibria']} equilibria, "
                       f"{c['sources']} sources, {c['collisions']} collisions")
            if case.golden_path.exists():
                problems = diff_golden(load_golden(case), new)
                if not problems:
                    print(f"same {case.id}: {summary}")
                    continue
                print(f"CHANGED {case.id}: {summary}")
                for line in problems:
                    print("    " + line.replace("\n", "\n    "))
            else:
                print(f"new {case.id}: {summary}")
            changed += 1
            if not args.check:
                case.golden_path.write_text(_dump(new))
    total = sum(p.stat().st_size for p in GOLDEN_DIR.glob("*.json"))
    print(f"goldens: {total / 1024:.1f} KiB in {GOLDEN_DIR.relative_to(ROOT)}")
    return 1 if args.check and changed else 0


def _dump(golden: dict) -> str:
    """JSON with one trajectory sample / event per line (readable diffs in review)."""
    head = {k: v for k, v in golden.items() if k not in ("events", "trajectory")}
    lines = json.dumps(head, indent=1)[:-2] + ",\n"
    for key in ("events", "trajectory"):
        rows = ",\n".join("  " + json.dumps(r) for r in golden[key])
        lines += f' "{key}": [\n{rows}\n ],\n'
    return lines[:-2] + "\n}\n"


if __name__ == "__main__":
    sys.exit(main())
