"""Controllers on grid maps: import each map with seeded start/goal pairs, run a sweep, print the table.

    python tools/realmaps.py ../shared/maps --pairs 10 --out results/realmaps_dev.csv [--force] [--markdown]
    python tools/realmaps.py heldout/ --pairs 2 --out results/realmaps_heldout.csv --by kind
    python tools/realmaps.py --table results/realmaps_dev.csv            # the table of a finished sweep

Every map (a ``.map`` / ``.yaml`` file, or a directory of them) becomes ``--pairs`` worlds with
``import_map(path, pairs=N, seed=S)`` (robot, sensor and cell as the importer's defaults); every
(world, controller, episode seed) runs once through the bench sweep (rows streamed to ``--out`` and its
JSON Lines copy; ``--resume`` finishes an interrupted sweep, ``--force`` overwrites a finished one, e.g. a
committed ``results/`` file). The table gives, per map (or per map kind with ``--by kind``, the part of
the name before the first digit) and controller: goal reached / episodes (95 % Wilson interval), median
path / optimal over the successes, episodes with a contact, median steps and the median cost of a step
(µs: wall time / steps). ``--markdown`` prints it for the README.
"""

from __future__ import annotations

import re
import statistics
import sys
from collections import defaultdict
from pathlib import Path

from _args import ArgumentParser, controllers, existing_path, one_line, positive_int, result_file

from ebapf_sim.bench import check_sweep, plan_tasks
from ebapf_sim.bench.results import read_rows, run_sweep
from ebapf_sim.bench.stats import path_ratio, wilson_interval
from ebapf_sim.controllers import controller_names
from ebapf_sim.world import MAP_SUFFIXES, import_map


def map_files(paths: list[Path]) -> list[Path]:
    out: list[Path] = []
    for p in paths:
        if p.is_dir():
            out += sorted(f for f in p.iterdir() if f.suffix in MAP_SUFFIXES)
        else:
            out.append(p)
    return out


def group_of(world: str, by: str) -> str:
    stem = re.sub(r"_(pair|scen)\d+$", "", world)
    if by == "kind":
        return re.split(r"[-_]?\d", stem, maxsplit=1)[0] or stem
    return stem


def table(rows: list[dict], by: str, markdown: bool) -> str:
    groups: dict[tuple[str, str], list[dict]] = defaultdict(list)
    controllers: list[str] = []
    for r in rows:
        groups[group_of(r["world"], by), r["controller"]].append(r)
        groups["all", r["controller"]].append(r)
        if r["controller"] not in controllers:
            controllers.append(r["controller"])
    names = sorted({g for g, _ in groups if g != "all"}) + ["all"]
    registry = controller_names()
    controllers.sort(key=lambda c: registry.index(c) if c in registry else len(registry))
    head = ["map" if by == "map" else "kind", "controller", "reached", "95 % CI", "path/opt", "contact eps",
            "steps", "µs/step"]
    lines = []
    for g in names:
        for c in controllers:
            rs = [r for r in groups.get((g, c), []) if not r.get("error")]
            if not rs:
                continue
            n = len(rs)
            k = sum(bool(r["reached_goal"]) for r in rs)
            lo, hi = wilson_interval(k, n)
            ratios = [x for r in rs if r["reached_goal"] and (x := path_ratio(r)) is not None]
            contact = sum(1 for r in rs if (r["collisions"] or 0) > 0)
            steps = statistics.median(r["steps"] for r in rs)
            us = statistics.median(r["wall_time_s"] / max(r["steps"], 1) * 1e6 for r in rs)
            lines.append([g, c, f"{k}/{n}", f"{100 * lo:.0f}–{100 * hi:.0f} %",
                          f"{statistics.median(ratios):.2f}×" if ratios else "—", f"{contact}/{n}", f"{steps:.0f}",
                          f"{us:.0f}"])
    if markdown:
        out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        out += ["| " + " | ".join(f"**{x}**" if line[0] == "all" and i == 0 else x for i, x in enumerate(line))
                + " |" for line in lines]
        return "\n".join(out)
    widths = [max([len(h), *(len(line[i]) for line in lines)]) for i, h in enumerate(head)]
    fmt = "  ".join(f"{{:{'<' if i < 2 else '>'}{w}}}" for i, w in enumerate(widths))
    return "\n".join([fmt.format(*head)] + [fmt.format(*line) for line in lines])


def main() -> int:
    ap = ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("maps", nargs="*", type=existing_path, help="map files or directories of them")
    ap.add_argument("--pairs", type=positive_int, default=10, help="seeded start/goal pairs per map")
    ap.add_argument("--seed", type=int, default=0, help="seed of the pairs")
    ap.add_argument("--seeds", type=positive_int, default=1, help="episode seeds per pair (0..N-1)")
    ap.add_argument("-c", "--controllers", type=controllers, default="apf,ebapf,ebapf_plus")
    ap.add_argument("--workers", type=positive_int, default=2)
    ap.add_argument("--out", type=Path, default=Path("results/realmaps.csv"))
    ap.add_argument("--resume", action="store_true")
    ap.add_argument("--force", action="store_true", help="overwrite --out")
    ap.add_argument("--by", choices=("map", "kind"), default="map")
    ap.add_argument("--markdown", action="store_true")
    ap.add_argument("--table", type=result_file, help="only print the table of this finished sweep's CSV")
    args = ap.parse_args()
    if args.table is not None:
        if args.maps:
            ap.error("--table: prints a finished sweep; give no maps with it")
        with one_line(ap):
            rows = read_rows(args.table)
        if not [r for r in rows if not r.get("error")]:
            ap.error(f"--table {args.table}: holds no finished episode")
        print(table(rows, args.by, args.markdown))
        return 0
    if not args.maps:
        ap.print_usage(sys.stderr)
        ap.error("give map files or directories of them (or --table CSV)")
    with one_line(ap):
        return sweep(ap, args)


def sweep(ap: ArgumentParser, args) -> int:
    if args.out.parent.is_dir():  # before the maps' import and the plan: a finished sweep is not touched
        check_sweep(args.out, resume=args.resume, force=args.force)
    worlds = []
    for path in map_files(args.maps):
        worlds += import_map(path, pairs=args.pairs, seed=args.seed).worlds
    if not worlds:
        ap.error(f"maps: no {' / '.join(MAP_SUFFIXES)} file in {', '.join(map(str, args.maps))}")
    tasks = plan_tasks(worlds, args.controllers, range(args.seeds))
    done = [0, len(tasks)]

    def start(kept: int, to_run: int) -> None:
        done[1] = to_run
        if kept:
            print(f"resuming: {kept} episodes kept, {to_run} to run", file=sys.stderr, flush=True)

    def tick(row: dict) -> None:
        done[0] += 1
        print(f"[{done[0]}/{done[1]}] {row['world']} {row['controller']}: {row['outcome']} "
              f"{row['steps']} steps", file=sys.stderr, flush=True)

    args.out.parent.mkdir(parents=True, exist_ok=True)
    rows = run_sweep(tasks, args.out, resume=args.resume, force=args.force, workers=args.workers, on_start=start,
                     on_row=tick)
    print(table(rows, args.by, args.markdown))
    return 0


if __name__ == "__main__":
    sys.exit(main())
