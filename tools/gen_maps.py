"""Write seeded MovingAI-format maps of every kind (held-out material for the real-map evaluation).

    python tools/gen_maps.py --out DIR [--seeds 100-105] [--size 64] [--kinds room,maze,...]

Writes ``DIR/KIND-SIZE-SEED.map`` for each kind and seed; see :mod:`ebapf_sim.mapgen`.
"""

from __future__ import annotations

import argparse

from _args import ArgumentParser, int_in, int_list, names_in, new_or_dir

from ebapf_sim.mapgen import KINDS, generate, to_movingai

MIN_SIZE, MAX_SIZE = 32, 4096  # every kind makes a usable map from 32 cells (warehouses need 22)


def seed_list(text: str) -> list[int]:
    """``A-B`` (B excluded, B > A) or a comma list; seeds are >= 0."""
    a, dash, b = text.partition("-")
    try:
        seeds = list(range(int(a), int(b))) if dash else int_list(0)(text)
    except (ValueError, argparse.ArgumentTypeError):
        raise argparse.ArgumentTypeError(f"expected A-B (B excluded) or a comma list of seeds >= 0, got {text!r}"
                                         ) from None
    if dash and not 0 <= int(a) < int(b):
        raise argparse.ArgumentTypeError(f"{text}: an empty range (A-B needs 0 <= A < B; B is excluded)")
    return seeds


def main() -> None:
    ap = ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=new_or_dir, required=True, help="directory (created if needed)")
    ap.add_argument("--seeds", type=seed_list, default="100-105", help="a range A-B (B excluded) or a comma list")
    ap.add_argument("--size", type=int_in(MIN_SIZE, MAX_SIZE), default=64, help=f"cells a side, {MIN_SIZE}-{MAX_SIZE}")
    ap.add_argument("--kinds", type=names_in(KINDS, "kind"), default=",".join(KINDS))
    args = ap.parse_args()
    try:
        args.out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        ap.error(f"--out {args.out}: {exc.strerror or exc}")
    for kind in args.kinds:
        for seed in args.seeds:
            path = args.out / f"{kind}-{args.size}-{seed}.map"
            path.write_text(to_movingai(generate(kind, seed, args.size)))
            print(path)


if __name__ == "__main__":
    main()
