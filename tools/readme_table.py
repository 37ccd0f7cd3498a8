"""Turn bench result files into the README's markdown tables.

    ebapf bench --suite all -c apf,ebapf,random_walk,virtual_target,ebapf_plus --seeds 20 --out results/all.csv
    python tools/readme_table.py results/all.csv [more.csv ...]
    python tools/readme_table.py --by-kind results/generated.csv     # generated worlds, one line per kind
    python tools/readme_table.py --scenes results/moving.csv         # worlds that move: contacts by kind

One row per world, one column per controller: success rate over the episodes (with its 95 % Wilson
interval), the median path length over optimal of the successful episodes, and the share of episodes
with a contact when it is not zero.
"""

from __future__ import annotations

import re
import statistics

from _args import ArgumentParser, one_line, result_file

from ebapf_sim.bench import read_rows, summarize
from ebapf_sim.bench.stats import episode_rows, wilson_interval


def cell(s) -> str:
    if not s.episodes:
        return "—"
    text = f"{s.successes}/{s.episodes} ({100 * s.ci_low:.0f}–{100 * s.ci_high:.0f} %)"
    if s.median_ratio is not None:
        text += f" · {s.median_ratio:.2f}×"
    if s.contact_share:
        text += f" · contacts {100 * s.contact_share:.0f} %"
    return text


def table(paths: list, *, by_kind: bool = False) -> None:
    rows = [r for p in paths for r in read_rows(p)]
    if by_kind:  # gen-maze-7 -> gen-maze: one line per generated kind
        rows = [{**r, "world": re.sub(r"-\d+$", "", r["world"])} for r in rows]
    groups = summarize(rows)
    worlds = list(dict.fromkeys(g.world for g in groups))
    ctrls = list(dict.fromkeys(g.controller for g in groups))
    by = {(g.world, g.controller): g for g in groups if g.params == "{}"}
    print("| world | " + " | ".join(f"`{c}`" for c in ctrls) + " |")
    print("|---|" + "---|" * len(ctrls))
    for w in worlds:
        print(f"| {w} | " + " | ".join(cell(by[(w, c)]) if (w, c) in by else "—" for c in ctrls) + " |")


def scenes(paths: list) -> None:
    """One line per world x controller: episodes that succeeded (every robot at its goal), the mean
    contacts per episode by kind (static / mover / robot, summed over a fleet's robots) and the median
    simulated time to the goal (until the last robot arrived) of the successful episodes."""
    rows = [r for p in paths for r in read_rows(p) if not r.get("error")]
    episodes = episode_rows(rows)
    groups: dict[tuple[str, str], list] = {}
    for r in episodes:
        groups.setdefault((r["world"], r["controller"]), []).append(r)
    print("| world | controller | success (95 % CI) | contacts per episode: static · mover · robot | "
          "time to goal (s, median) |")
    print("|---|---|---|---|---|")
    for (w, c), rs in groups.items():
        k, n = sum(bool(r["reached_goal"]) for r in rs), len(rs)
        lo, hi = wilson_interval(k, n)
        kinds = " · ".join(f"{statistics.mean(r[f'contacts_{kind}'] or 0 for r in rs):.2f}"
                           for kind in ("static", "mover", "robot"))
        times = [r["sim_time_s"] or r["steps"] * 0.05 for r in rs if r["reached_goal"]]
        t = f"{statistics.median(times):.1f}" if times else "—"
        print(f"| {w} | `{c}` | {k}/{n} ({100 * lo:.0f}–{100 * hi:.0f} %) | {kinds} | {t} |")


def main() -> None:
    ap = ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("csv", nargs="+", type=result_file, help="result files of `ebapf bench` (CSV, or the JSONL beside)")
    how = ap.add_mutually_exclusive_group()
    how.add_argument("--by-kind", action="store_true", help="generated worlds: a line per kind (gen-maze-7: gen-maze)")
    how.add_argument("--scenes", action="store_true", help="worlds that move: contacts by kind, time to goal")
    args = ap.parse_args()
    with one_line(ap):
        for p in args.csv:
            if not read_rows(p):
                ap.error(f"argument csv: {p}: holds no result rows")
        if args.scenes:
            scenes(args.csv)
        else:
            table(args.csv, by_kind=args.by_kind)


if __name__ == "__main__":
    main()
