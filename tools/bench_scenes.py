"""What movers and extra robots cost a step (not a test: prints figures, and JSON with ``--json``).

One 20 m x 20 m world with 16 square pillars; ``M`` people-like movers (circles of 0.3 m at 0.6 m/s
bouncing on seeded straight paths across the middle) and ``N`` robots (starts down the left side, goals
down the right side, EB-APF each). Every scene runs the real episode loop (no recording) for a fixed
number of steps (or until every robot is done); the step cost is the wall time per step, split by the
episode's phase timer (sensing includes the cast against the moving shapes, mapping the forgetting
map's carving). ``per_robot_us`` is the step cost divided by the number of robots.

    python tools/bench_scenes.py [--movers 0,5,20] [--robots 1,4,8] [--steps 600] [--repeats 3] [--json]
"""

from __future__ import annotations

import json
import statistics
import time

import numpy as np
from _args import ArgumentParser, int_in, int_list, one_line, positive_int

from ebapf_sim.episode import PHASES, Episode, PhaseTimer
from ebapf_sim.world import WorldSpec, world_from_dict

SIZE = 20.0


def scene(movers: int, robots: int, seed: int = 7) -> WorldSpec:
    """The benchmark scene with ``movers`` movers and ``robots`` robots."""
    rng = np.random.default_rng(seed)
    pillars = [[[x, y], [x + 0.6, y], [x + 0.6, y + 0.6], [x, y + 0.6]]
               for x in (4.0, 8.0, 12.0, 16.0) for y in (3.0, 7.5, 12.0, 16.5)]
    data: dict = {"name": f"scene-m{movers}-r{robots}", "bounds": [0.0, 0.0, SIZE, SIZE],
                  "obstacles": [{"polygon": p} for p in pillars], "movers": []}
    for _ in range(movers):
        if rng.random() < 0.5:  # across the middle, vertically or horizontally
            x = float(rng.uniform(5.0, 15.0))
            path = [[x, 1.0], [x, SIZE - 1.0]]
        else:
            y = float(rng.uniform(2.0, SIZE - 2.0))
            path = [[4.0, y], [SIZE - 4.0, y]]
        data["movers"].append({"circle": {"center": path[0], "radius": 0.3}, "path": path, "speed": 0.6,
                               "start_offset_m": float(rng.uniform(0.0, 10.0))})
    ys = np.linspace(2.0, SIZE - 2.0, robots) if robots > 1 else np.array([SIZE / 2])
    if robots == 1:
        data["robot"] = {"start": [1.0, float(ys[0])]}
        data["goal"] = {"position": [SIZE - 1.0, float(ys[0])]}
    else:
        data["robots"] = [{"start": [1.0, float(y)], "goal": [SIZE - 1.0, float(ys[::-1][k])]}
                          for k, y in enumerate(ys)]
    return world_from_dict(data)


def measure(world: WorldSpec, steps: int) -> dict:
    timer = PhaseTimer()
    ep = Episode(world, "ebapf", seed=0, timer=timer, max_steps=steps)
    ep.reset()
    t0 = time.perf_counter()
    while ep.outcome == "running":
        ep.step()
    wall = time.perf_counter() - t0
    n = max(ep.steps, 1)
    return {"steps": ep.steps, "step_us": 1e6 * wall / n,
            **{f"{p}_us": 1e6 * timer.seconds[p] / n for p in PHASES if p != "record"}}


def main() -> None:
    ap = ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--movers", type=int_list(0, 1000), default="0,5,20", help="comma list of mover counts, 0-1000")
    ap.add_argument("--robots", type=int_list(1, 100), default="1,4,8", help="comma list of robot counts, 1-100")
    ap.add_argument("--steps", type=int_in(1, 10_000_000), default=600)
    ap.add_argument("--repeats", type=positive_int, default=3)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    with one_line(ap):
        report(args)


def report(args) -> None:
    measure(scene(5, 4), 50)  # warm-up: imports, the compiled kernels' first calls
    rows = []
    for nm in args.movers:
        for nr in args.robots:
            world = scene(nm, nr)
            runs = [measure(world, args.steps) for _ in range(args.repeats)]
            best = min(runs, key=lambda r: r["step_us"])  # the least disturbed run on a shared machine
            best.update(movers=nm, robots=nr, per_robot_us=best["step_us"] / nr,
                        step_us_median=statistics.median(r["step_us"] for r in runs))
            rows.append(best)
    if args.json:
        print(json.dumps(rows, indent=1))
        return
    print(f"{'movers':>6} {'robots':>6} {'steps':>6} {'step µs':>8} {'/robot':>7}   "
          + " ".join(f"{p:>8}" for p in PHASES if p != "record"))
    for r in rows:
        print(f"{r['movers']:>6} {r['robots']:>6} {r['steps']:>6} {r['step_us']:>8.0f} {r['per_robot_us']:>7.0f}   "
              + " ".join(f"{r[p + '_us']:>8.0f}" for p in PHASES if p != "record"))


if __name__ == "__main__":
    main()
