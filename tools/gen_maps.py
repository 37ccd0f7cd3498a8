"""Write seeded MovingAI-format maps of every kind (held-out material for the real-map evaluation).

    python tools/gen_maps.py --out DIR [--seeds 100-105] [--size 64] [--kinds room,maze,...]

Writes ``DIR/KIND-SIZE-SEED.map`` for each kind and seed; see :mod:`ebapf_sim.mapgen`.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ebapf_sim.mapgen import KINDS, generate, to_movingai


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--seeds", default="100-105", help="a range A-B (B excluded) or a comma list")
    ap.add_argument("--size", type=int, default=64)
    ap.add_argument("--kinds", default=",".join(KINDS))
    args = ap.parse_args()
    if "-" in args.seeds:
        a, b = (int(x) for x in args.seeds.split("-"))
        seeds = list(range(a, b))
    else:
        seeds = [int(x) for x in args.seeds.split(",")]
    args.out.mkdir(parents=True, exist_ok=True)
    for kind in args.kinds.split(","):
        for seed in seeds:
            path = args.out / f"{kind}-{args.size}-{seed}.map"
            path.write_text(to_movingai(generate(kind, seed, args.size)))
            print(path)


if __name__ == "__main__":
    main()
