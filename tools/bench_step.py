"""Per-step cost of the simulation loop, and its breakdown (not a test: prints figures).

Runs the real episode loop (``run_episode``) on a 20 m x 20 m world with about 50 obstacles
(36 rays, 0.1 m cells, no recording) and on a 100 m x 100 m world of the same obstacle density
(1000 x 1000 cells). The per-step time is the median of the intervals between consecutive steps;
the breakdown times each part inside the same loop through thin timing subclasses patched into
the episode module (physics = pymunk stepping + clearance query, sensing = ray cast, mapping =
grid integration, field = potential/force at the robot, control = the controller minus the field).
``full_field_us`` is one recomputation of the whole field image (display only, never per step).

    python tools/bench_step.py [--json] [--steps N] [--repeats K] [--record]

With ``--record`` it also runs the 20 m episode recorded to a temporary .rrd and reports
``record_ratio`` = recorded / unrecorded wall time of the same episode.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

import ebapf_sim.episode as episode_mod
from ebapf_sim.field import PotentialField
from ebapf_sim.grid import OccupancyGrid
from ebapf_sim.physics import Simulation
from ebapf_sim.sensors import RangeSensor
from ebapf_sim.world import WorldError, WorldSpec, world_from_dict

PARTS = ("physics", "sensing", "mapping", "field", "control")


def clutter_world(size: float, n_obstacles: int, seed: int = 11) -> WorldSpec:
    """A square world with ``n_obstacles`` random discs and convex polygons, start and goal in opposite corners."""
    rng = np.random.default_rng(seed)
    start, goal = (1.05, 1.05), (size - 1.05, size - 1.05)
    obstacles, centres = [], []
    tries = 0
    while len(obstacles) < n_obstacles and tries < 100 * n_obstacles:
        tries += 1
        c = rng.uniform(2.0, size - 2.0, 2)
        r = rng.uniform(0.3, 0.8)
        if min(math.dist(c, start), math.dist(c, goal)) < r + 1.5:
            continue
        if any(math.dist(c, o) < r + ro + 0.9 for o, ro in centres):
            continue
        centres.append((c, r))
        if rng.random() < 0.5:
            obstacles.append({"circle": {"center": c.tolist(), "radius": float(r)}})
        else:
            k = int(rng.integers(3, 7))
            a = rng.uniform(0, 2 * math.pi) + np.arange(k) * 2 * math.pi / k
            obstacles.append({"polygon": np.column_stack([c[0] + r * np.cos(a), c[1] + r * np.sin(a)]).tolist()})
    data = {"name": f"bench-{size:g}m", "bounds": [0.0, 0.0, size, size], "robot": {"start": list(start)},
            "goal": {"position": list(goal)}, "sensor": {"rays": 36, "range": 3.0}, "obstacles": obstacles}
    try:
        return world_from_dict(data)
    except WorldError as exc:  # pragma: no cover - the draw above keeps clear of start and goal
        raise SystemExit(f"could not build the benchmark world: {exc}") from None


class Timers:
    def __init__(self) -> None:
        self.t = dict.fromkeys((*PARTS, "act"), 0.0)


def patched_classes(timers: Timers):
    """Timing subclasses of the loop's parts (the library itself carries no timing code)."""
    pc = time.perf_counter
    t = timers.t

    class TSim(Simulation):
        def step(self, force):
            t0 = pc()
            super().step(force)
            t["physics"] += pc() - t0

        def clearance(self, *a, **k) -> float:
            t0 = pc()
            c = super().clearance(*a, **k)
            t["physics"] += pc() - t0
            return c

    class TSensor(RangeSensor):
        def scan(self, origin, heading_rad, rng=None):
            t0 = pc()
            s = super().scan(origin, heading_rad, rng)
            t["sensing"] += pc() - t0
            return s

    class TGrid(OccupancyGrid):
        def integrate(self, scan):
            t0 = pc()
            n = super().integrate(scan)
            t["mapping"] += pc() - t0
            return n

    orig_sample = PotentialField.sample

    def sample(self, *a, **k):
        t0 = pc()
        s = orig_sample(self, *a, **k)
        t["field"] += pc() - t0
        return s

    return TSim, TSensor, TGrid, sample, orig_sample


def run_timed(world: WorldSpec, steps: int, controller: str = "ebapf", recorder=None):
    """Run one episode; return (per-step interval median us, wall time of the whole call (s), result)."""
    stamps: list[float] = []
    t0 = time.perf_counter()
    res = episode_mod.run_episode(world, controller, seed=0, max_steps=steps, recorder=recorder,
                                  on_step=lambda _s: stamps.append(time.perf_counter()), compute_optimal=False)
    wall = time.perf_counter() - t0  # the whole call: recorder start-up and finalisation included
    dts = np.diff(np.asarray(stamps)) * 1e6
    return float(np.median(dts)) if dts.size else float("nan"), wall, res


def breakdown(world: WorldSpec, steps: int) -> dict[str, float]:
    timers = Timers()
    TSim, TSensor, TGrid, sample, orig_sample = patched_classes(timers)
    saved = (episode_mod.Simulation, episode_mod.RangeSensor, episode_mod.OccupancyGrid)
    episode_mod.Simulation, episode_mod.RangeSensor, episode_mod.OccupancyGrid = TSim, TSensor, TGrid
    PotentialField.sample = sample
    try:
        from ebapf_sim.controllers.ebapf import EbapfController

        orig_act = EbapfController.act

        def act(self, obs):
            t0 = time.perf_counter()
            out = orig_act(self, obs)
            timers.t["act"] += time.perf_counter() - t0
            return out

        EbapfController.act = act
        try:
            _, _, res = run_timed(world, steps)
        finally:
            EbapfController.act = orig_act
    finally:
        episode_mod.Simulation, episode_mod.RangeSensor, episode_mod.OccupancyGrid = saved
        PotentialField.sample = orig_sample
    n = max(res.steps, 1)
    t = timers.t
    parts = {k: t[k] / n * 1e6 for k in PARTS}
    parts["control"] = max(0.0, (t["act"] - t["field"]) / n * 1e6)
    return parts


def full_field_us(world: WorldSpec, steps: int, repeats: int = 5) -> float:
    """Cost of one whole field image on the grid an episode has built."""
    from ebapf_sim.controllers import make_controller

    ctrl = make_controller("ebapf")
    seen: dict[str, object] = {}

    class Keep:
        def wants_field(self, step, grid_changed, sources_changed):
            return False

        def begin(self, world, meta):
            pass

        def log_step(self, rec):
            seen["grid"] = rec.grid

        def end(self, result, events):
            pass

    episode_mod.run_episode(world, ctrl, seed=0, max_steps=steps, recorder=Keep(), compute_optimal=False)
    grid = seen["grid"]
    goal = np.array(world.goal.position)
    times = []
    for _ in range(repeats):
        fresh = ctrl._make_field(ctrl.task)  # no cached parts: the whole recomputation
        t0 = time.perf_counter()
        fresh.image(grid, goal, ())
        times.append(time.perf_counter() - t0)
    return statistics.median(times) * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--steps", type=int, default=3000, help="control steps per episode")
    ap.add_argument("--repeats", type=int, default=3, help="episodes per figure (median)")
    ap.add_argument("--record", action="store_true", help="also measure the recorded/unrecorded wall-time ratio")
    args = ap.parse_args()

    small = clutter_world(20.0, 50)
    big = clutter_world(100.0, 1250)
    run_timed(small, 200)  # warm-up (imports, caches)
    small_runs = [run_timed(small, args.steps) for _ in range(args.repeats)]
    big_runs = [run_timed(big, args.steps) for _ in range(args.repeats)]
    step_us = statistics.median(r[0] for r in small_runs)
    big_us = statistics.median(r[0] for r in big_runs)
    parts = breakdown(small, args.steps)
    big_parts = breakdown(big, args.steps)
    out = {
        "step_us": round(step_us, 1),
        "big_world_step_us": round(big_us, 1),
        "big_over_small": round(big_us / step_us, 3),
        "full_field_us": round(full_field_us(small, args.steps), 1),
        "big_full_field_us": round(full_field_us(big, args.steps, repeats=2), 1),
        "parts_us": {k: round(v, 1) for k, v in parts.items()},
        "big_parts_us": {k: round(v, 1) for k, v in big_parts.items()},
        "steps": args.steps,
        "small_world": {"obstacles": len(small.obstacles), "edges": int(small.edges().shape[0]), "cells": 200 * 200,
                        "episode_steps": small_runs[0][2].steps},
        "big_world": {"obstacles": len(big.obstacles), "edges": int(big.edges().shape[0]), "cells": 1000 * 1000,
                      "episode_steps": big_runs[0][2].steps},
    }
    if args.record:
        from ebapf_sim.recording import RerunRecorder

        ratios, sizes = [], []
        with tempfile.TemporaryDirectory() as tmp:
            for k in range(args.repeats):
                plain = run_timed(small, args.steps)[1]
                path = Path(tmp) / f"bench{k}.rrd"
                rec = run_timed(small, args.steps, recorder=RerunRecorder(path))[1]
                ratios.append(rec / plain)
                sizes.append(path.stat().st_size)
        out["record_ratio"] = round(statistics.median(ratios), 3)
        out["record_mb"] = round(statistics.median(sizes) / 1e6, 2)
    if args.json:
        print(json.dumps(out))
        return
    sw = out["small_world"]
    print(f"20 m world ({sw['obstacles']} obstacles, {sw['edges']} edges, 200x200 cells)")
    print(f"  median step: {out['step_us']:.1f} us")
    for k in PARTS:
        print(f"    {k:8s} {out['parts_us'][k]:7.1f} us")
    print(f"  whole field image once: {out['full_field_us']:.0f} us")
    print(f"100 m world ({out['big_world']['obstacles']} obstacles, 1000x1000 cells)")
    print(f"  median step: {out['big_world_step_us']:.1f} us  ({out['big_over_small']:.2f} x the 20 m world)")
    for k in PARTS:
        print(f"    {k:8s} {out['big_parts_us'][k]:7.1f} us")
    print(f"  whole field image once: {out['big_full_field_us']:.0f} us")
    if args.record:
        print(f"recording: recorded/unrecorded wall time {out['record_ratio']:.2f}, file {out['record_mb']:.1f} MB")


if __name__ == "__main__":
    main()
