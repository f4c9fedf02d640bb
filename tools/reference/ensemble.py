"""Ensembles of history heads trained on one body (issue 19, reference only): does combining several heads' modes
beat the best single head?

Each member is a whole model (``train_head.py``'s ``last.pt``); its target-agent forecasts on ``--data`` (K modes
ranked by ``disp``, world frame, and their probabilities) are computed once and cached in ``--cache``. Three ways to
turn M members' K modes into K:

- ``nms``: the union of the M K modes, each with its probability / M; greedily the most probable mode whose endpoint
  is more than ``r`` m from every mode kept (filled up with the most probable rest), each kept mode's probability
  the mass of the modes nearest to it;
- ``kmeans``: ``nms``'s picks as centres, then ``iters`` rounds of assigning every mode to the nearest centre (by
  endpoint) and moving the centre to the probability-weighted mean trajectory of its modes;
- ``match``: member 0's K modes, each averaged with the mode of every other member that an optimal one-to-one
  matching of the endpoints (of the K! permutations, the least total distance) pairs with it; probabilities alike.

    python tools/reference/ensemble.py --data $DATA/av1_val.tpcnd --cache $RUNS/ens_val.pt \\
        $RUNS/h10m/last.pt $RUNS/h10ms2/last.pt ...

The combination functions are numpy only (tested in ``test_metrics.py``); the forecasts need torch.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import sys

import numpy as np


def nms(trajs: np.ndarray, p: np.ndarray, k: int, r: float) -> list[int]:
    """Indices of ``k`` modes of ``trajs`` [N, T, 2] by probability ``p`` [N], endpoints pairwise more than ``r``
    apart where possible (then the most probable of the rest)."""
    order = np.argsort(-p, kind="stable")
    picked: list[int] = []
    for i in order:
        if len(picked) == k:
            break
        if all(np.linalg.norm(trajs[i, -1] - trajs[j, -1]) > r for j in picked):
            picked.append(int(i))
    for i in order:
        if len(picked) == k:
            break
        if int(i) not in picked:
            picked.append(int(i))
    return picked


def cluster(trajs: np.ndarray, p: np.ndarray, k: int, r: float, iters: int) -> tuple[np.ndarray, np.ndarray]:
    """``nms`` (``iters`` = 0) or ``kmeans`` of the module docstring: ``k`` trajectories and their probabilities
    (summing to 1), most probable first."""
    c = trajs[nms(trajs, p, k, r)].copy()
    for _ in range(iters):
        a = np.linalg.norm(trajs[:, None, -1] - c[None, :, -1], axis=2).argmin(1)
        for j in range(k):
            m = a == j
            if m.any():
                c[j] = (p[m, None, None] * trajs[m]).sum(0) / p[m].sum()
    a = np.linalg.norm(trajs[:, None, -1] - c[None, :, -1], axis=2).argmin(1)
    w = np.array([p[a == j].sum() for j in range(k)])
    o = np.argsort(-w, kind="stable")
    return c[o], w[o] / max(float(w.sum()), 1e-12)


def match(members: list[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray]:
    """``match`` of the module docstring for one scene: ``members`` [(trajs [K, T, 2], probs [K])], member 0's
    order kept."""
    t0, p0 = members[0]
    k = len(t0)
    perms = np.array(list(itertools.permutations(range(k))))
    ts, ps = [t0], [p0]
    for t, p in members[1:]:
        d = np.linalg.norm(t0[:, None, -1] - t[None, :, -1], axis=2)
        best = perms[np.argmin(d[np.arange(k)[None], perms].sum(1))]
        ts.append(t[best])
        ps.append(p[best])
    return np.mean(ts, 0), np.mean(ps, 0)


def report(preds, probs, gts) -> dict:
    """The six metrics, how often the first mode is the best one and the ECE (evaluate.py's definitions)."""
    import evaluate as EV
    import metrics

    m = metrics.evaluate(list(preds), list(gts))
    cal = EV.calibration(list(probs), list(preds), list(gts))
    out = {k: round(v, 4) for k, v in m.items() if k != "scenes"}
    out.update(top_is_best=round(cal["top_is_best"], 3), ece=round(cal["ece"], 3))
    return out


def forecasts(ck: str, data: str):
    """The target agent's modes (ranked by ``disp``, world frame), probabilities and ground truth on every scene of
    ``data`` with a full future."""
    import data as D
    import evaluate as EV
    import model as M

    model = M.load_weights(ck)
    ds = D.Dataset(data)
    preds, probs, gts = [], [], []
    for _, s, _, _, world, prob in EV.predict(model, ds, np.arange(len(ds)), 16, "cpu", "disp"):
        if s.mask[0]:
            preds.append(world[0])
            probs.append(prob[0])
            gts.append(s.gt_world[0])
    return np.array(preds), np.array(probs), np.array(gts)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", required=True)
    p.add_argument("--cache", required=True, help="file for the members' forecasts (computed once, then read back)")
    p.add_argument("--radii", default="1,1.5,2,2.5,3", help="nms / kmeans radii r (m)")
    p.add_argument("members", nargs="+", help="train_head.py last.pt files")
    a = p.parse_args(argv)
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    import torch

    torch.set_num_threads(1)
    got = torch.load(a.cache, weights_only=False) if os.path.exists(a.cache) else {}
    for ck in a.members:
        if ck not in got:
            got[ck] = forecasts(ck, a.data)
            torch.save(got, a.cache)
    mem = [got[ck] for ck in a.members]
    gts = mem[0][2]
    for ck, (pr, pb, _) in zip(a.members, mem):
        print(json.dumps({"member": ck, **report(pr, pb, gts)}), flush=True)
    k = mem[0][0].shape[1]
    allt = np.concatenate([pr for pr, _, _ in mem], 1)
    allp = np.concatenate([pb for _, pb, _ in mem], 1) / len(mem)
    for r in [float(v) for v in a.radii.split(",")]:
        for iters, name in ((0, "nms"), (3, "kmeans")):
            out = [cluster(t, q, k, r, iters) for t, q in zip(allt, allp)]
            res = report(np.array([o[0] for o in out]), np.array([o[1] for o in out]), gts)
            print(json.dumps({"method": name, "r": r, "members": len(mem), **res}), flush=True)
    out = [match([(m[0][s], m[1][s]) for m in mem]) for s in range(len(gts))]
    res = report(np.array([o[0] for o in out]), np.array([o[1] for o in out]), gts)
    print(json.dumps({"method": "match", "members": len(mem), **res}), flush=True)


if __name__ == "__main__":
    main()
