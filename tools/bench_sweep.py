"""Time one benchmark sweep serially, with N local workers and (optionally) on Ray; check the rows agree.

Usage::

    python tools/bench_sweep.py --suite paper --controllers apf,ebapf --seeds 10 --repeats 3 [--workers 2] [--ray]
                                [--json]

The modes take turns within each repeat (so a change in machine load hits them alike); the report
gives every wall time, the median and best speed-up over the serial run, the 1-minute load average
before each repeat, and whether every mode produced the serial rows (minus ``wall_time_s``), after one untimed
episode (the first-call costs: compiled kernels loaded, which forked workers then inherit); ``--json``
prints it as one JSON object (the progress lines go to stderr).
Not a test: timings belong here, never in the test suite.
"""

from __future__ import annotations

import json
import os
import statistics
import sys
import time

from _args import ArgumentParser, controllers, one_line, positive_int

from ebapf_sim import bench
from ebapf_sim.bench.results import robot_key
from ebapf_sim.catalog import default_worlds_dir
from ebapf_sim.world import load_world


def timed(tasks: list[bench.Task], **kw) -> tuple[float, list[dict]]:
    """Wall time of one sweep and its comparable rows (one per robot), sorted by key."""
    t0 = time.perf_counter()
    with bench.open_sweep(tasks, **kw) as rows:  # a list of rows per task
        got = sorted((bench.comparable(r) for task_rows in rows for r in task_rows), key=robot_key)
    return time.perf_counter() - t0, got


def main() -> None:
    ap = ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--suite", default="paper", choices=bench.SUITES)
    ap.add_argument("--controllers", type=controllers, default="apf,ebapf")
    ap.add_argument("--seeds", type=positive_int, default=10)
    ap.add_argument("--repeats", type=positive_int, default=3)
    ap.add_argument("--workers", type=positive_int, default=2)
    ap.add_argument("--ray", action="store_true", help="also time --backend ray (Ray start-up included)")
    ap.add_argument("--json", action="store_true", help="print one JSON object (progress on stderr)")
    args = ap.parse_args()
    with one_line(ap):
        report(args)


def report(args) -> None:
    log = sys.stderr if args.json else sys.stdout
    worlds = [load_world(p) for p in bench.suite_files(args.suite, default_worlds_dir())]
    tasks = bench.plan_tasks(worlds, args.controllers, range(args.seeds))
    modes = {"serial": {"workers": 1}, f"local x{args.workers}": {"workers": args.workers}}
    if args.ray:
        modes[f"ray x{args.workers}"] = {"workers": args.workers, "backend": "ray"}
        bench.check_backend("ray")
    print(f"{len(tasks)} episodes: {len(worlds)} worlds x {','.join(args.controllers)} x {args.seeds} seeds; "
          f"{os.cpu_count()} CPUs", file=log)
    timed(tasks[:1], workers=1)  # untimed: this process loads the compiled kernels once (forked workers inherit them)
    times: dict[str, list[float]] = {m: [] for m in modes}
    loads: list[float] = []
    reference = None
    same = {m: True for m in modes}
    for i in range(args.repeats):
        loads.append(os.getloadavg()[0])
        print(f"repeat {i + 1}: load average {loads[-1]:.2f}", end="", flush=True, file=log)
        for mode, kw in modes.items():
            wall, rows = timed(tasks, **kw)
            reference = rows if reference is None else reference
            same[mode] &= rows == reference
            times[mode].append(wall)
            print(f" · {mode} {wall:.2f} s", end="", flush=True, file=log)
        print(file=log)
    base = times["serial"]
    out = {"suite": args.suite, "controllers": args.controllers, "seeds": args.seeds, "episodes": len(tasks),
           "worlds": len(worlds), "cpus": os.cpu_count(), "load_avg_1m": loads, "modes": {}}
    for mode, ts in times.items():
        ratios = [b / t for b, t in zip(base, ts, strict=True)]
        out["modes"][mode] = {"wall_s": ts, "median_s": statistics.median(ts), "best_s": min(ts),
                              "speedup_median": statistics.median(ratios), "speedup_best": min(base) / min(ts),
                              "rows_identical": same[mode]}
    if args.json:
        print(json.dumps(out))
        return
    for mode, m in out["modes"].items():
        print(f"{mode:>10}: median {m['median_s']:6.2f} s, best {m['best_s']:6.2f} s, speed-up median "
              f"{m['speedup_median']:.2f}x (best-to-best {m['speedup_best']:.2f}x), "
              f"rows {'identical to serial' if m['rows_identical'] else 'DIFFER from serial'}")


if __name__ == "__main__":
    main()
