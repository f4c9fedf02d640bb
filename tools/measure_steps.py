#!/usr/bin/env python3
"""The input-contract numbers of docs/ENGINE.md ("Input contract") for Argoverse 1 CSV sequences (stdlib only).

    python3 tools/measure_steps.py FILE_OR_DIR...

Frames as the importer gives them (docs/DATA.md): the rank of a row's timestamp among the AGENT's 50; the observed
frames are 0..=19. Prints the largest |X| or |Y| of any row, and the largest distance between consecutive observed
points of one track per frame of gap (metres per frame), with the file, track and frames where it occurs.
"""
import csv
import math
import os
import sys
from collections import defaultdict


def files(args):
    for a in args:
        if os.path.isdir(a):
            for root, _, names in os.walk(a):
                yield from (os.path.join(root, n) for n in sorted(names) if n.endswith(".csv"))
        else:
            yield a


def main(args):
    if not args:
        sys.exit(__doc__)
    n_files, max_coord, steps = 0, 0.0, []
    for path in files(args):
        n_files += 1
        with open(path, newline="") as fh:
            rows = list(csv.DictReader(fh))
        rank = {t: k for k, t in enumerate(sorted({float(r["TIMESTAMP"]) for r in rows if r["OBJECT_TYPE"] == "AGENT"}))}
        tracks = defaultdict(list)
        for r in rows:
            x, y, t = float(r["X"]), float(r["Y"]), float(r["TIMESTAMP"])
            max_coord = max(max_coord, abs(x), abs(y))
            if rank.get(t, 99) <= 19:
                tracks[r["TRACK_ID"]].append((rank[t], x, y))
        for track, pts in tracks.items():
            pts.sort()
            for a, b in zip(pts, pts[1:]):
                if b[0] > a[0]:
                    steps.append((math.hypot(b[1] - a[1], b[2] - a[2]) / (b[0] - a[0]), path, track, a[0], b[0]))
    steps.sort(reverse=True)
    print(f"files {n_files}, consecutive observed pairs {len(steps)}, largest |X| or |Y| {max_coord:.1f} m")
    for s, path, track, fa, fb in steps[:3]:
        print(f"step {s:.2f} m per frame: {os.path.basename(path)} track {track} frames {fa} -> {fb}")


if __name__ == "__main__":
    main(sys.argv[1:])
