"""Where the bytes of an .rrd go: per-entity chunk counts and sizes (uncompressed arrow bytes).

Usage: python tools/rrd_size.py FILE.rrd [--top N]
"""

from __future__ import annotations

import collections
import os
import warnings

from _args import ArgumentParser, existing_file, positive_int
from rerun.chunk import RrdReader


def main() -> None:
    ap = ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("rrd", type=existing_file)
    ap.add_argument("--top", type=positive_int, default=20, help="show the N largest entities")
    args = ap.parse_args()
    size: collections.Counter[str] = collections.Counter()
    chunks: collections.Counter[str] = collections.Counter()
    rows: collections.Counter[str] = collections.Counter()
    warnings.filterwarnings("ignore", "RRD file has no footer")  # only store() needs one; stream() is used
    try:
        for chunk in RrdReader(args.rrd).stream():
            size[chunk.entity_path] += chunk.to_record_batch().nbytes
            chunks[chunk.entity_path] += 1
            rows[chunk.entity_path] += chunk.num_rows
    except (RuntimeError, ValueError) as exc:  # rerun's word for a file it cannot read
        ap.error(f"argument rrd: {args.rrd}: not a readable .rrd ({' '.join(str(exc).split())})")
    total = sum(size.values())
    if not total:
        ap.error(f"argument rrd: {args.rrd}: holds no chunks")
    print(f"{args.rrd}: {os.path.getsize(args.rrd) / 2**20:.2f} MiB on disk, {total / 2**20:.2f} MiB of arrow data "
          f"in {sum(chunks.values())} chunks")
    print(f"{'entity':32s} {'MiB':>8s} {'share':>6s} {'chunks':>7s} {'rows':>8s}")
    for entity, n in size.most_common(args.top):
        print(f"{entity:32s} {n / 2**20:8.3f} {n / total:6.1%} {chunks[entity]:7d} {rows[entity]:8d}")


if __name__ == "__main__":
    main()
