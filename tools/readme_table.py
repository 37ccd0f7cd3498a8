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
import sys
from pathlib import Path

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


def main(paths: list[str], *, by_kind: bool = False) -> None:
    rows = [r for p in paths for r in read_rows(Path(p))]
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


def scenes(paths: list[str]) -> None:
    """One line per world x controller: episodes that succeeded (every robot at its goal), the mean
    contacts per episode by kind (static / mover / robot, summed over a fleet's robots) and the median
    simulated time to the goal (until the last robot arrived) of the successful episodes."""
    rows = [r for p in paths for r in read_rows(Path(p)) if not r.get("error")]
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


if __name__ == "__main__":
    flags = {"--by-kind", "--scenes"}
    args = [a for a in sys.argv[1:] if a not in flags]
    if not args:
        sys.exit(__doc__)
    if "--scenes" in sys.argv:
        scenes(args)
    else:
        main(args, by_kind="--by-kind" in sys.argv)
