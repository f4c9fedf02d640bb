"""Occupied voxels per scene with the hard voxel floor (MODEL.md 3.2) and with the reference-only ``soft_voxels``
option (:func:`model.voxelize_soft`: four voxels per point), as the cost of running the latter.

Run: ``python tools/reference/voxel_count.py $DATA/av1_val.tpcnd [--voxel-size 0.2]``; prints one JSON line.
"""

import argparse
import json
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import data as D  # noqa: E402
import model as M  # noqa: E402


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("dataset")
    p.add_argument("--voxel-size", type=float, default=0.2)
    p.add_argument("--crop", type=float, default=48.0)
    a = p.parse_args(argv)
    ds = D.Dataset(a.dataset)
    points = hard = soft = 0
    most = [0, 0, 0]
    for i in range(len(ds)):
        x = M.collate([D.make_sample(ds.scene(i), a.crop).inp])
        pos, batch = x["positions"], x["batch"]
        nh = len(M.voxelize(pos, batch, a.voxel_size)[1])
        ns = len(M.voxelize_soft(pos, batch, a.voxel_size)[2])
        points, hard, soft = points + pos.shape[0], hard + nh, soft + ns
        most = [max(most[0], pos.shape[0]), max(most[1], nh), max(most[2], ns)]
    print(json.dumps({"scenes": len(ds), "points": points, "hard_voxels": hard, "soft_voxels": soft,
                      "ratio": soft / max(hard, 1), "most_points": most[0], "most_hard_voxels": most[1],
                      "most_soft_voxels": most[2]}))


if __name__ == "__main__":
    main()
