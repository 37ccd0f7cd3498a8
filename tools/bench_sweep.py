"""Time one benchmark sweep serially, with N local workers and (optionally) on Ray; check the rows agree.

Usage::

    python tools/bench_sweep.py --suite paper --controllers apf,ebapf --seeds 10 --repeats 3 [--workers 2] [--ray]

The modes take turns within each repeat (so a change in machine load hits them alike); the report
gives every wall time, the median and best speed-up over the serial run, the 1-minute load average
before each repeat, and whether every mode produced the serial rows (minus ``wall_time_s``).
Not a test: timings belong here, never in the test suite.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

from ebapf_sim import bench
from ebapf_sim.catalog import default_worlds_dir
from ebapf_sim.world import load_world


def timed(tasks: list[bench.Task], **kw) -> tuple[float, list[dict]]:
    """Wall time of one sweep and its comparable rows, sorted by key."""
    t0 = time.perf_counter()
    with bench.open_sweep(tasks, **kw) as rows:
        got = sorted((bench.comparable(r) for r in rows), key=bench.row_key)
    return time.perf_counter() - t0, got


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--suite", default="paper", choices=bench.SUITES)
    ap.add_argument("--controllers", default="apf,ebapf")
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--ray", action="store_true", help="also time --backend ray (Ray start-up included)")
    args = ap.parse_args()

    worlds = [load_world(p) for p in bench.suite_files(args.suite, default_worlds_dir())]
    tasks = bench.plan_tasks(worlds, args.controllers.split(","), range(args.seeds))
    modes = {"serial": {"workers": 1}, f"local x{args.workers}": {"workers": args.workers}}
    if args.ray:
        modes[f"ray x{args.workers}"] = {"workers": args.workers, "backend": "ray"}
    print(f"{len(tasks)} episodes: {len(worlds)} worlds x {args.controllers} x {args.seeds} seeds; "
          f"{os.cpu_count()} CPUs")
    times: dict[str, list[float]] = {m: [] for m in modes}
    reference = None
    same = {m: True for m in modes}
    for i in range(args.repeats):
        print(f"repeat {i + 1}: load average {os.getloadavg()[0]:.2f}", end="", flush=True)
        for mode, kw in modes.items():
            wall, rows = timed(tasks, **kw)
            reference = rows if reference is None else reference
            same[mode] &= rows == reference
            times[mode].append(wall)
            print(f" · {mode} {wall:.2f} s", end="", flush=True)
        print()
    base = times["serial"]
    for mode, ts in times.items():
        ratios = [b / t for b, t in zip(base, ts, strict=True)]
        print(f"{mode:>10}: median {statistics.median(ts):6.2f} s, best {min(ts):6.2f} s, speed-up median "
              f"{statistics.median(ratios):.2f}x (best-to-best {min(base) / min(ts):.2f}x), "
              f"rows {'identical to serial' if same[mode] else 'DIFFER from serial'}")


if __name__ == "__main__":
    main()
