"""Import grid maps and report what came out: time, obstacles, holes, edges, and the area check.

    python tools/import_maps.py ../shared/maps            # every .map / .yaml in the directory
    python tools/import_maps.py MAP.map MAP.yaml --repeat 5 --json

Each map is imported ``--repeat`` times with one seeded pair (``import_map(path, pairs=1, seed=0)``) and
the median wall time is reported (the first import includes Python's lazy imports: it is run once
before timing). The area check is ``obstacle area == blocked area + filled area`` to 1e-9 relative.
"""

from __future__ import annotations

import json
import statistics
import sys
import time
from pathlib import Path

from _args import ArgumentParser, existing_path, one_line, positive_int

from ebapf_sim.world import MAP_SUFFIXES, import_map


def measure(path: Path, repeat: int) -> dict:
    import_map(path, pairs=1, seed=0)  # warm-up: lazy imports, file cache
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        result = import_map(path, pairs=1, seed=0)
        times.append(time.perf_counter() - t0)
    world = result.worlds[0]
    grid = result.grid
    expected = result.blocked_area_m2 + result.filled_area_m2
    return {
        "map": path.name, "kind": grid.kind, "cols": grid.cols, "rows": grid.rows, "cell_m": grid.cell_m,
        "import_s": statistics.median(times), "obstacles": len(world.obstacles),
        "holes": sum(len(o.holes) for o in world.obstacles),
        "vertices": sum(len(r) for o in world.obstacles for r in o.rings), "edges": int(world.edges().shape[0]),
        "blocked_m2": result.blocked_area_m2, "filled_m2": result.filled_area_m2,
        "filled_regions": result.filled_regions, "obstacle_m2": result.obstacle_area_m2,
        "area_ok": abs(result.obstacle_area_m2 - expected) <= 1e-9 * max(expected, 1.0),
        "radius_m": world.robot.radius_m, "start": world.robot.start, "goal": world.goal.position,
    }


def main() -> int:
    parser = ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("paths", nargs="+", type=existing_path, help="map files, or directories of them")
    parser.add_argument("--repeat", type=positive_int, default=3, help="timed imports per map (median reported)")
    parser.add_argument("--json", action="store_true", help="print one JSON object per map instead of a table")
    args = parser.parse_args()
    files = []
    for p in args.paths:
        found = sorted(f for f in p.iterdir() if f.suffix in MAP_SUFFIXES) if p.is_dir() else [p]
        if not found:
            parser.error(f"argument paths: {p}: no {' / '.join(MAP_SUFFIXES)} file in the directory")
        files += found
    with one_line(parser):
        rows = [measure(f, args.repeat) for f in files]
    if args.json:
        for row in rows:
            print(json.dumps(row))
    else:
        print("| map | size (cells) | cell (m) | import (s) | obstacles | holes | edges | blocked m² | filled m² "
              "(regions) | obstacle m² | area check |")
        print("|---|---|---|---|---|---|---|---|---|---|---|")
        for r in rows:
            print(f"| {r['map']} | {r['cols']} × {r['rows']} | {r['cell_m']:g} | {r['import_s']:.2f} | "
                  f"{r['obstacles']} | {r['holes']} | {r['edges']} | {r['blocked_m2']:.4g} | "
                  f"{r['filled_m2']:.4g} ({r['filled_regions']}) | {r['obstacle_m2']:.4g} | "
                  f"{'ok' if r['area_ok'] else 'MISMATCH'} |")
    return 0 if all(r["area_ok"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
