"""Evaluate ``ebapf_plus`` against ``apf`` and ``ebapf``: hand-made worlds and generated worlds.

Runs every world in ``worlds/`` for ``--seeds`` seeds (default 20) and ``--gen-seeds`` generated worlds
per kind (default 25: seeds 0..24 of clutter, u-trap, corridor, maze; episode seed = world seed), with
``--workers`` forked processes (default 2), and prints one row per world / kind and controller:
success, median path ratio (path length / optimal length, failures count as +inf), contacts (sum),
median steps. The default ``max_steps`` (4000) and every controller's default parameters are used.

    python tools/eval_plus.py                       # everything (several minutes)
    python tools/eval_plus.py --only worlds --seeds 5
    python tools/eval_plus.py --only generated --controllers ebapf_plus --gen-seeds 10
    python tools/eval_plus.py --controllers ebapf_plus --set leave_memory=false   # an ablation
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from collections import defaultdict
from multiprocessing import get_context
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
KINDS = ("clutter", "u-trap", "corridor", "maze")


def _job(job: tuple[str, str, int, str, tuple]) -> tuple[str, str, int, bool, float, int, int]:
    from ebapf_sim.episode import run_episode
    from ebapf_sim.world import load_world
    from ebapf_sim.worldgen import generate_world

    source, ref, seed, controller, overrides = job
    world = load_world(ref) if source == "file" else generate_world(ref, seed)
    label = Path(ref).stem if source == "file" else f"gen:{ref}"
    r = run_episode(world, controller, seed=seed, params=dict(overrides) if overrides else None)
    ratio = r.path_length_m / r.optimal_length_m if (r.reached_goal and r.optimal_length_m) else math.inf
    return label, controller, seed, r.reached_goal, ratio, r.collisions, r.steps


def _median(xs: list[float]) -> float:
    return statistics.median(xs) if xs else math.nan


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20, help="seeds per world file")
    ap.add_argument("--gen-seeds", type=int, default=25, help="generated worlds per kind")
    ap.add_argument("--controllers", default="apf,ebapf,ebapf_plus")
    ap.add_argument("--only", choices=("all", "worlds", "generated"), default="all")
    ap.add_argument("--pattern", default="*", help="glob for world files (stem)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="NAME=VALUE",
                    help="ebapf_plus / ebapf_mem parameter override (ablations; repeatable)")
    args = ap.parse_args(argv)
    ctrls = [c.strip() for c in args.controllers.split(",") if c.strip()]
    sets = tuple(tuple(kv.split("=", 1)) for kv in args.overrides)
    if any(len(kv) != 2 for kv in sets):
        ap.error("--set: expected NAME=VALUE")

    def ov(c: str) -> tuple:
        return sets if c in ("ebapf_plus", "ebapf_mem") else ()

    jobs: list[tuple[str, str, int, str, tuple]] = []
    if args.only in ("all", "worlds"):
        for f in sorted((ROOT / "worlds").glob(f"{args.pattern}.toml")):
            jobs += [("file", str(f), s, c, ov(c)) for c in ctrls for s in range(args.seeds)]
    if args.only in ("all", "generated"):
        jobs += [("gen", k, s, c, ov(c)) for k in KINDS for c in ctrls for s in range(args.gen_seeds)]
    t0 = time.perf_counter()
    with get_context("fork").Pool(args.workers) as pool:
        rows = pool.map(_job, jobs, chunksize=1)
    by: dict[tuple[str, str], list] = defaultdict(list)
    for label, c, seed, ok, ratio, coll, steps in rows:
        by[(label, c)].append((seed, ok, ratio, coll, steps))
    print(f"{'world / kind':22s} {'controller':11s} {'success':>9s} {'med ratio':>9s} {'contacts':>8s} "
          f"{'med steps':>9s}  failed seeds")
    overall: dict[str, list[int]] = defaultdict(lambda: [0, 0])
    labels = list(dict.fromkeys(label for label, _ in by))
    for label in labels:
        for c in ctrls:
            rs = by.get((label, c))
            if not rs:
                continue
            n_ok = sum(r[1] for r in rs)
            if label.startswith("gen:"):
                overall[c][0] += n_ok
                overall[c][1] += len(rs)
            fails = [r[0] for r in rs if not r[1]]
            print(f"{label:22s} {c:11s} {n_ok:4d}/{len(rs):<4d} {_median([r[2] for r in rs]):9.2f} "
                  f"{sum(r[3] for r in rs):8d} {_median([r[4] for r in rs]):9.0f}  {fails if fails else ''}")
        print()
    for c, (ok, n) in overall.items():
        print(f"generated overall      {c:11s} {ok:4d}/{n:<4d} ({100.0 * ok / n:.0f} %)")
    print(f"\n{len(jobs)} episodes in {time.perf_counter() - t0:.0f} s with {args.workers} workers")
    return 0


if __name__ == "__main__":
    sys.exit(main())
