"""Write the procedural benchmark suite: N worlds of each kind as world files.

    python tools/generate_suite.py OUT_DIR [--per-kind 25] [--seed0 0]
    ebapf bench OUT_DIR/*.toml -c apf,ebapf,ebapf_plus --seeds 20 --out results/generated.csv

Files are named ``gen_<kind>_<seed>.toml``; the same arguments always give the same files.
"""

from __future__ import annotations

from _args import ArgumentParser, new_or_dir, nonneg_int, positive_int

from ebapf_sim.worldgen import KINDS, generate_world


def main() -> None:
    ap = ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out_dir", type=new_or_dir, help="directory (created if needed)")
    ap.add_argument("--per-kind", type=positive_int, default=25)
    ap.add_argument("--seed0", type=nonneg_int, default=0)
    args = ap.parse_args()
    try:
        args.out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        ap.error(f"out_dir {args.out_dir}: {exc.strerror or exc}")
    for kind in KINDS:
        for seed in range(args.seed0, args.seed0 + args.per_kind):
            path = args.out_dir / f"gen_{kind.replace('-', '_')}_{seed}.toml"
            path.write_text(generate_world(kind, seed).to_toml())
    print(f"wrote {len(KINDS) * args.per_kind} worlds to {args.out_dir}")


if __name__ == "__main__":
    main()
