"""Evaluate ``ebapf_plus`` and its ablations: success, contacts, path ratio, steps and step cost per world set.

World sets (``--sets``, comma-separated):

* ``worlds``: every ``worlds/*.toml`` file, ``--seeds`` episode seeds each;
* ``gen``: generated worlds of every kind, world seeds ``--gen A:B`` (tuning: 0:100; held out:
  100:200), one episode each (episode seed = world seed);
* ``maps``: the world files matched by ``--maps GLOB`` (e.g. imported real maps), ``--seeds`` each.

Controllers (``--controllers``): registered names, plus the ablations of ``ebapf_plus`` (each
mechanism switched off, the rest unchanged): ``plus-no-nav`` (straight-line attraction instead of
the navigation function: the paper's field with the short repulsion), ``plus-no-learn`` (the
window's rim starts at straight-line distances), ``plus-no-sources`` (no paper source at an
equilibrium), ``plus-no-repulsion`` (no obstacle repulsion). ``--ablation`` is short for ``ebapf_plus`` and
all four.

Rows: success with its Wilson 95 % interval, contacts (sum, and episodes with any), median path
ratio over the successes (path / optimal), median steps, the mean wall time of a step (µs: whole
episode / steps) and the median over episodes of the 99th percentile of the controller's own
``act`` (µs). ``--json FILE`` writes every episode.

    python tools/eval_plus.py --sets gen --gen 100:200 --ablation          # the held-out ablation
    python tools/eval_plus.py --sets worlds --seeds 5 --controllers ebapf,ebapf_plus
    python tools/eval_plus.py --sets maps --maps 'maps/*.toml' --seeds 2 --controllers apf,ebapf,ebapf_plus
"""

from __future__ import annotations

import argparse
import functools
import glob
import json
import math
import re
import statistics
import sys
import time
from collections import defaultdict
from multiprocessing import get_context
from pathlib import Path

from _args import ArgumentParser, controllers, names_in, one_line, positive_int, writable_file

ROOT = Path(__file__).resolve().parent.parent
ABLATIONS = ("plus-no-nav", "plus-no-learn", "plus-no-sources", "plus-no-repulsion")


def make(name: str):
    """A controller instance (or registered name) for a row label."""
    from ebapf_sim.controllers import make_controller
    from ebapf_sim.controllers.ebapf_plus import EbapfPlusController

    if name not in ABLATIONS:
        return make_controller(name)
    flag = {"plus-no-nav": "NAVIGATION", "plus-no-learn": "LEARN", "plus-no-sources": "SOURCES",
            "plus-no-repulsion": "REPULSION"}[name]
    cls = type("Ablated", (EbapfPlusController,), {flag: False, "name": name})
    return cls(cls.Params())


def _job(job: tuple[str, str, int, str]) -> dict:
    from ebapf_sim.episode import run_episode
    from ebapf_sim.world import load_world
    from ebapf_sim.worldgen import generate_world

    label, ref, seed, controller = job
    world = generate_world(ref, seed) if label.startswith("gen:") else load_world(ref)
    steps_t: list[float] = []
    ctrl = make(controller)
    act = ctrl.act

    def timed(obs, _act=act):
        t = time.perf_counter()
        out = _act(obs)
        steps_t.append(time.perf_counter() - t)
        return out
    ctrl.act = timed
    r = run_episode(world, ctrl, seed=seed, compute_optimal=True)
    wall = r.wall_time_s
    ratio = r.path_length_m / r.optimal_length_m if (r.reached_goal and r.optimal_length_m) else math.inf
    return {"set": label, "world": r.world, "controller": controller, "seed": seed, "reached": r.reached_goal,
            "outcome": r.outcome, "ratio": ratio, "contacts": r.collisions, "steps": r.steps,
            "step_us": 1e6 * wall / max(r.steps, 1),
            "act_p99_us": 1e6 * float(sorted(steps_t)[int(0.99 * (len(steps_t) - 1))]) if steps_t else math.nan}


def wilson(k: int, n: int) -> tuple[float, float]:
    if n == 0:
        return 0.0, 1.0
    z = 1.959963984540054
    p = k / n
    den = 1 + z * z / n
    mid = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return max(0.0, mid - half), min(1.0, mid + half)


def seed_range(text: str) -> range:
    """``A:B``, world seeds A..B-1 (0 <= A < B)."""
    a, colon, b = text.partition(":")
    try:
        lo, hi = int(a), int(b)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected A:B (world seeds A..B-1), got {text!r}") from None
    if not (colon and 0 <= lo < hi):
        raise argparse.ArgumentTypeError(f"{text}: an empty range (A:B needs 0 <= A < B; B is excluded)")
    return range(lo, hi)


def main(argv: list[str] | None = None) -> int:
    ap = ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sets", type=names_in(("worlds", "gen", "maps"), "set"), default="worlds,gen")
    ap.add_argument("--seeds", type=positive_int, default=5, help="episode seeds per world file")
    ap.add_argument("--gen", type=seed_range, default="100:200",
                    help="generated world seeds A:B (default: held out 100:200)")
    ap.add_argument("--maps", default="", help="glob of world files for the maps set")
    ap.add_argument("--controllers", type=functools.partial(controllers, extra=ABLATIONS), default="ebapf,ebapf_plus")
    ap.add_argument("--ablation", action="store_true", help="ebapf_plus and each of its mechanisms switched off")
    ap.add_argument("--workers", type=positive_int, default=2)
    ap.add_argument("--json", type=writable_file, help="write every episode to this file (checked first)")
    args = ap.parse_args(argv)
    from ebapf_sim.worldgen import KINDS

    ctrls = ["ebapf_plus", *ABLATIONS] if args.ablation else args.controllers
    sets = args.sets
    jobs: list[tuple[str, str, int, str]] = []
    if "worlds" in sets:
        for f in sorted((ROOT / "worlds").glob("*.toml")):
            jobs += [(f.stem, str(f), s, c) for c in ctrls for s in range(args.seeds)]
    if "gen" in sets:
        jobs += [(f"gen:{k}", k, s, c) for k in KINDS for c in ctrls for s in args.gen]
    if "maps" in sets:
        files = sorted(glob.glob(args.maps)) if args.maps else []
        if not files:
            ap.error(f"--maps: no file matches {args.maps!r}" if args.maps else "--sets maps: needs --maps GLOB")
        from ebapf_sim.world import load_world

        with one_line(ap):  # a bad world file fails here, not in a worker
            for f in files:
                load_world(f)
        jobs += [(re.split(r"[-_]", Path(f).stem)[0], f, s, c) for f in files for c in ctrls for s in range(args.seeds)]
    if not jobs:
        ap.error(f"--sets {','.join(sets)}: no episodes to run")
    t0 = time.perf_counter()
    with get_context("fork").Pool(args.workers) as pool:
        rows = pool.map(_job, jobs, chunksize=1)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))
    by: dict[tuple[str, str], list[dict]] = defaultdict(list)
    for r in rows:
        by[(r["set"], r["controller"])].append(r)
    print(f"{'set / world':26s} {'controller':18s} {'success':>8s} {'95 % CI':>11s} {'contacts':>9s} "
          f"{'med ratio':>9s} {'med steps':>9s} {'us/step':>8s} {'act p99':>8s}")
    total: dict[str, list[dict]] = defaultdict(list)
    for (label, c), rs in sorted(by.items()):
        total[c] += rs
        print(_row(label, c, rs))
    print()
    for c in ctrls:
        print(_row("ALL", c, total[c]))
    print(f"\n{len(rows)} episodes in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    return 0


def _row(label: str, c: str, rs: list[dict]) -> str:
    k = sum(r["reached"] for r in rs)
    lo, hi = wilson(k, len(rs))
    ratios = [r["ratio"] for r in rs if r["reached"]]
    contacts = sum(r["contacts"] for r in rs)
    touched = sum(r["contacts"] > 0 for r in rs)
    med = f"{statistics.median(ratios):.2f}" if ratios else "-"
    p99 = [r["act_p99_us"] for r in rs if not math.isnan(r["act_p99_us"])]
    return (f"{label:26s} {c:18s} {k:>3d}/{len(rs):<4d} {100 * lo:4.0f}-{100 * hi:3.0f} % {contacts:>4d} ({touched})"
            f" {med:>9s} {statistics.median(r['steps'] for r in rs):>9.0f} "
            f"{statistics.fmean(r['step_us'] for r in rs):>8.0f} "
            f"{(statistics.median(p99) if p99 else math.nan):>8.0f}")  # median over episodes


if __name__ == "__main__":
    sys.exit(main())
