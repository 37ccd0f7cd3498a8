"""What the Gymnasium layer costs (not a test: prints figures).

For each world: the wall time per step of ``run_episode`` (the controller inside the episode) and of the
same episode through ``NavEnv`` with ``ControllerPolicy`` (the controller outside, the action rotated to
the robot frame and back, the Gymnasium observation and info built every step), plus a random-action env
step; and, with ``rgb_array``, the one-off obstacle layer and the per-frame ``render()`` time. Medians over
``--repeats`` runs, after one untimed run of each world (loading the compiled kernels, warming caches).

    python tools/bench_gym.py [--worlds paper_wall_gap,paper_complex] [--controller ebapf] [--repeats 5] [--json]

A world is a name (``ebapf_sim.catalog.find_world``), a world file or a grid map.
"""

from __future__ import annotations

import json
import statistics
import time

from _args import ArgumentParser, one_line, positive_int
from _args import controller as controller_name

from ebapf_sim.episode import run_episode
from ebapf_sim.gym import ControllerPolicy, NavEnv, raster, resolve_world


def one_run(world_arg: str, world, controller: str) -> tuple[float, float, float, int]:
    """Per-step us of run_episode, of the env with the policy and of the env with random actions; the steps."""
    t0 = time.perf_counter()
    res = run_episode(world, controller, seed=0)
    loop_us = (time.perf_counter() - t0) / res.steps * 1e6

    env = NavEnv(world)
    policy = ControllerPolicy(controller)
    obs, _ = env.reset(seed=0)
    policy.reset(env)
    t0 = time.perf_counter()
    n, done = 0, False
    while not done:
        obs, _, terminated, truncated, _ = env.step(policy(obs))
        n += 1
        done = terminated or truncated or policy.gave_up
    env_us = (time.perf_counter() - t0) / n * 1e6
    if n != res.steps:
        raise SystemExit(f"{world_arg}: the env took {n} steps, run_episode {res.steps}")

    env = NavEnv(world, max_steps=500)
    env.action_space.seed(0)
    env.reset(seed=0)
    t0 = time.perf_counter()
    for _ in range(500):
        env.step(env.action_space.sample())
    random_us = (time.perf_counter() - t0) / 500 * 1e6
    return loop_us, env_us, random_us, res.steps


def measure(world_arg: str, controller: str, repeats: int) -> dict:
    world = resolve_world(world_arg)
    one_run(world_arg, world, controller)  # warm-up, untimed: the compiled kernels' loading, caches
    runs = [one_run(world_arg, world, controller) for _ in range(repeats)]
    loop_us, env_us, random_us = ([r[k] for r in runs] for k in range(3))
    steps = runs[-1][3]

    t0 = time.perf_counter()
    r = raster.Raster(world)
    layer_ms = (time.perf_counter() - t0) * 1e3
    env = NavEnv(world, render_mode="rgb_array")
    env.reset(seed=0)
    frames = []
    for _ in range(20):
        t0 = time.perf_counter()
        env.render()
        frames.append((time.perf_counter() - t0) * 1e3)
    loop, through = statistics.median(loop_us), statistics.median(env_us)
    return {"world": world.name, "controller": controller, "steps": steps, "run_episode_us_per_step": loop,
            "env_policy_us_per_step": through, "env_overhead_us_per_step": through - loop,
            "env_random_action_us_per_step": statistics.median(random_us), "image_px": list(r.shape),
            "obstacle_layer_ms": layer_ms, "render_ms_per_frame": statistics.median(frames)}


def main() -> None:
    ap = ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--worlds", default="paper_wall_gap,paper_complex")
    ap.add_argument("--controller", type=controller_name, default="ebapf")
    ap.add_argument("--repeats", type=positive_int, default=5, help="timed runs per world, after one untimed")
    ap.add_argument("--json", action="store_true", help="print one JSON object per world instead of a table")
    args = ap.parse_args()
    worlds = [w.strip() for w in args.worlds.split(",") if w.strip()]
    if not worlds:
        ap.error("argument --worlds: no world given")
    with one_line(ap):
        rows = [measure(w, args.controller, args.repeats) for w in worlds]
    if args.json:
        for row in rows:
            print(json.dumps(row))
        return
    print(f"{'world':<20} {'steps':>6} {'loop us':>8} {'env us':>8} {'+us':>6} {'random us':>10} "
          f"{'image':>9} {'layer ms':>9} {'frame ms':>9}")
    for r in rows:
        print(f"{r['world']:<20} {r['steps']:>6} {r['run_episode_us_per_step']:>8.1f} "
              f"{r['env_policy_us_per_step']:>8.1f} {r['env_overhead_us_per_step']:>6.1f} "
              f"{r['env_random_action_us_per_step']:>10.1f} "
              f"{'x'.join(map(str, r['image_px'])):>9} {r['obstacle_layer_ms']:>9.1f} {r['render_ms_per_frame']:>9.2f}")


if __name__ == "__main__":
    main()
