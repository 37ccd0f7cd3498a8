"""Time of the optimal-path reference per world (not a test: prints figures).

    python tools/bench_optimal.py                          # worlds/*.toml
    python tools/bench_optimal.py worlds ../shared/maps --pairs 2 --generated 5 --json
    python tools/bench_optimal.py MAP.map WORLD.toml --repeat 5

Paths are world files, grid maps (``.map``, ``.yaml``: imported with ``import_map(path, pairs=N,
seed=0)``, one world per pair) or directories of them; ``--generated N`` adds seeds ``0..N-1`` of
every ``worldgen`` kind. Each world is solved ``--repeat`` times with ``optimal.shortest_path`` (no
memo) after one warm-up run, and the medians are reported: ``build_s`` (union, inflation, corners,
tangent index, raster), ``search_s`` (the lazy A*) and ``total_s``, with the number of graph nodes
(start, goal and convex corners; 2 when the straight line is free) and the length.
"""

from __future__ import annotations

import json
import statistics
import sys
import time
from pathlib import Path

from _args import ArgumentParser, existing_path, nonneg_int, one_line, positive_int

from ebapf_sim import optimal
from ebapf_sim.world import WorldSpec, import_map, is_map_file, load_world
from ebapf_sim.worldgen import KINDS, generate_world

ROOT = Path(__file__).resolve().parent.parent


def worlds_at(path: Path, pairs: int) -> list[WorldSpec]:
    """The worlds a path names (a directory: its world files and maps, sorted)."""
    if path.is_dir():
        files = sorted(f for f in path.iterdir() if f.suffix == ".toml" or is_map_file(f))
        return [w for f in files for w in worlds_at(f, pairs)]
    if is_map_file(path):
        return list(import_map(path, pairs=pairs, seed=0).worlds)
    return [load_world(path)]


def measure(world: WorldSpec, repeat: int) -> dict:
    args = (world.obstacle_polygons(), world.robot.start, world.goal.position, world.robot.radius_m, world.bounds)
    optimal.shortest_path(*args)  # warm-up: lazy imports, caches
    build, search = [], []
    for _ in range(repeat):
        t0 = time.perf_counter()
        built = optimal._build(list(args[0]), *args[1:], optimal.QUAD_SEGS)
        t1 = time.perf_counter()
        path = built if isinstance(built, optimal.OptimalPath) else optimal._astar(*built)
        build.append(t1 - t0)
        search.append(time.perf_counter() - t1)
    nodes = 2 if isinstance(built, optimal.OptimalPath) else len(built[0].attrs)
    total = [b + s for b, s in zip(build, search, strict=True)]
    return {"world": world.name, "radius_m": world.robot.radius_m, "edges": int(world.edges().shape[0]),
            "nodes": nodes, "length_m": path.length_m, "build_s": statistics.median(build),
            "search_s": statistics.median(search), "total_s": statistics.median(total)}


def main() -> int:
    parser = ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("paths", nargs="*", type=existing_path, default=[ROOT / "worlds"],
                        help="world files, grid maps, or directories of them (default: worlds/)")
    parser.add_argument("--pairs", type=positive_int, default=1, help="seeded start/goal pairs per grid map")
    parser.add_argument("--generated", type=nonneg_int, default=0, help="seeds per worldgen kind to add")
    parser.add_argument("--repeat", type=positive_int, default=3, help="timed runs per world (medians reported)")
    parser.add_argument("--json", action="store_true", help="print one JSON object per world instead of a table")
    args = parser.parse_args()
    with one_line(parser, OSError):
        worlds = []
        for p in args.paths:
            found = worlds_at(p, args.pairs)
            if not found:  # a directory without world files or maps
                parser.error(f"argument paths: {p}: no world file or grid map in the directory")
            worlds += found
    worlds += [generate_world(kind, seed) for kind in KINDS for seed in range(args.generated)]
    if not args.json:
        print("| world | radius (m) | edges | nodes | length (m) | build (s) | search (s) | total (s) |")
        print("|---|---|---|---|---|---|---|---|")
    for world in worlds:
        row = measure(world, args.repeat)
        if args.json:
            print(json.dumps(row), flush=True)
        else:
            length = "unreachable" if row["length_m"] is None else f"{row['length_m']:.3f}"
            print(f"| {row['world']} | {row['radius_m']:g} | {row['edges']} | {row['nodes']} | {length} | "
                  f"{row['build_s']:.3f} | {row['search_s']:.3f} | {row['total_s']:.3f} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
