"""Start-to-exit wall time of the ``ebapf`` command (not a test: prints figures).

Runs ``python -m ebapf_sim run WORLD --record FILE`` (the README's first command, without the install) in a
fresh interpreter ``--repeats`` times and reports the median, min and max wall time from the process's start
to its exit, next to the bare interpreter's (``python -c pass``). With ``--against DIR`` the same command runs
from another checkout too (e.g. a ``git worktree`` of an older commit), the checkouts taking turns within each
repeat so that both see the same machine load::

    python tools/bench_cli.py [--repeats N] [--world worlds/paper_wall_gap.toml] [--no-record]
                              [--against DIR ...] [--json]

Each checkout runs with its own directory first on ``PYTHONPATH`` and as the working directory. The numba
cache of each checkout is warm after its first run (the first run of a new install also compiles the
kernels: ``tools/bench_step.py --first-run`` reports that).
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _args import ArgumentParser, existing_dir, positive_int

ROOT = Path(__file__).resolve().parent.parent


def timed(cmd: list[str], cwd: Path) -> float:
    """Wall time (s) of one process, start to exit; a failing command stops the benchmark."""
    env = {**os.environ, "PYTHONPATH": str(cwd) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    t0 = time.perf_counter()
    res = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if res.returncode != 0:
        raise SystemExit(f"{cwd}: {' '.join(cmd)} failed ({res.returncode}): {res.stderr.strip()[-400:]}")
    return wall


def summary(values: list[float]) -> dict[str, float]:
    return {"median_s": round(statistics.median(values), 3), "min_s": round(min(values), 3),
            "max_s": round(max(values), 3)}


def main() -> None:
    ap = ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=positive_int, default=7, help="runs per checkout (median reported)")
    ap.add_argument("--world", default="worlds/paper_wall_gap.toml", help="world file, relative to each checkout")
    ap.add_argument("--no-record", action="store_true", help="run without --record")
    ap.add_argument("--against", type=existing_dir, action="append", default=[],
                    help="another checkout to time in turn")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args()
    if not (ROOT / args.world).is_file():
        ap.error(f"--world {args.world}: {'not a file' if (ROOT / args.world).exists() else 'no such world file'}"
                 + ("" if Path(args.world).is_absolute() else f" in {ROOT}"))
    checkouts = [ROOT, *[p.resolve() for p in args.against]]
    for c in checkouts[1:]:
        if not (c / "ebapf_sim").is_dir() or not (c / args.world).is_file():
            ap.error(f"--against {c}: not a checkout with {args.world}")
    walls: dict[str, list[float]] = {str(c): [] for c in checkouts}
    floor: list[float] = []
    with tempfile.TemporaryDirectory() as tmp:

        def command(k: int) -> list[str]:
            cmd = [sys.executable, "-m", "ebapf_sim", "run", args.world]
            return cmd if args.no_record else [*cmd, "--record", str(Path(tmp) / f"run{k}.rrd")]

        for k, c in enumerate(checkouts):  # warm-up, as timed: each checkout's kernel cache, the OS file cache
            timed(command(k), c)
        for _ in range(args.repeats):
            floor.append(timed([sys.executable, "-c", "pass"], ROOT))
            for k, c in enumerate(checkouts):
                walls[str(c)].append(timed(command(k), c))
    out = {"command": f"ebapf run {args.world}" + ("" if args.no_record else " --record FILE"),
           "repeats": args.repeats, "interpreter": summary(floor),
           "checkouts": {c: summary(v) for c, v in walls.items()},
           "load_avg_1m": round(os.getloadavg()[0], 2)}
    if args.json:
        print(json.dumps(out))
        return
    print(f"{out['command']}: start to exit, {args.repeats} runs each (load {out['load_avg_1m']})")
    print(f"  {'python -c pass':40s} median {out['interpreter']['median_s']:.3f} s")
    for c, s in out["checkouts"].items():
        print(f"  {c:40s} median {s['median_s']:.3f} s  (min {s['min_s']:.3f}, max {s['max_s']:.3f})")


if __name__ == "__main__":
    main()
