"""History-only MLP baseline (issue 12): the agent's own 20 normalised positions -> 6 modes x 30 points + scores.

Each agent is normalised as MODEL.md section 2 normalises a scene's target: origin at its t = 19 point, +x along its
heading (the same 0.5 m rule, ``model.rotation_of``). Input: the 20 local positions divided by 10 m (40 numbers).
Network: 3 hidden layers of 256 (ReLU) -> 6 x 30 x 2 offsets (metres, local frame) + 6 scores. Loss: winner-takes-all
smooth-L1 (beta 1, summed over x and y, averaged over T) on the mode with the lowest endpoint error, plus
cross-entropy of the scores against that mode. Trained on every agent of the train split with all 20 observed and all
30 future frames (target and others alike), Adam lr 1e-3, step decay x0.1 at 70 % and 90 %. Evaluated on the target
of each validation scene with metrics.py (modes ranked by score for K = 1). The model sees nothing but the agent's own
history: no other agent, no map.

    python tools/reference/mlp_baseline.py --train $DATA/av1_train.tpcnd --val $DATA/av1_val.tpcnd \\
        --out $RUNS/mlp --epochs 40 --seed 1
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as Fn

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import data as D  # noqa: E402
import metrics  # noqa: E402
import model as M  # noqa: E402

SCALE = 10.0


def agent_samples(ds: D.Dataset, target_only: bool):
    """(inputs [N, 40] f32, futures [N, 30, 2] f32 local, origins [N, 2] f64, rotations [N, 2] f64, gt world)."""
    xs, ys, os_, rs, gw = [], [], [], [], []
    for s in range(len(ds)):
        sc = ds.scene(s)
        for i in range(len(sc.kind)):
            if sc.kind[i] == M.KIND_LANE or (target_only and sc.kind[i] != M.KIND_TARGET):
                continue
            if not sc.fully_observed(i):
                continue
            xy, fr = sc.observed_of(i)
            fxy, _ = sc.future_of(i)
            o, rot = M.rotation_of(xy, fr)
            xs.append(M.to_local(xy, o, rot).reshape(-1) / SCALE)
            ys.append(M.to_local(fxy, o, rot))
            os_.append(o)
            rs.append(rot)
            gw.append(fxy)
    return (np.asarray(xs, np.float32), np.asarray(ys, np.float32), np.asarray(os_), np.asarray(rs), np.asarray(gw))


class MLP(nn.Module):
    def __init__(self, k: int = 6, t: int = 30, hidden: int = 256):
        super().__init__()
        self.k, self.t = k, t
        self.body = nn.Sequential(nn.Linear(40, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(),
                                  nn.Linear(hidden, hidden), nn.ReLU())
        self.traj = nn.Linear(hidden, k * t * 2)
        self.score = nn.Linear(hidden, k)

    def forward(self, x):
        h = self.body(x)
        return self.traj(h).reshape(-1, self.k, self.t, 2), self.score(h)


def wta_loss(traj, score, gt):
    end = torch.linalg.norm(traj[:, :, -1] - gt[:, None, -1], dim=-1)
    k = end.argmin(1)
    best = traj[torch.arange(len(k)), k]
    reg = Fn.smooth_l1_loss(best, gt, beta=1.0, reduction="none").sum(-1).mean(-1).mean()
    return reg + Fn.cross_entropy(score, k), reg


@torch.no_grad()
def evaluate(model, x, o, r, gw):
    model.eval()
    traj, score = model(torch.from_numpy(x))
    order = torch.argsort(score, dim=1, descending=True, stable=True).numpy()
    traj = traj.numpy()
    preds = []
    for n in range(len(x)):
        preds.append(M.to_world(traj[n][order[n]], o[n], r[n]))
    model.train()
    return metrics.evaluate(preds, list(gw))


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--train", required=True)
    p.add_argument("--val", required=True)
    p.add_argument("--out", required=True, help="directory: model.pt and result.json")
    p.add_argument("--epochs", type=int, default=40)
    p.add_argument("--batch", type=int, default=128)
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--threads", type=int, default=1)
    a = p.parse_args(argv)
    torch.set_num_threads(a.threads)
    torch.manual_seed(a.seed)
    os.makedirs(a.out, exist_ok=True)
    t0 = time.time()
    xtr, ytr, _, _, _ = agent_samples(D.Dataset(a.train), target_only=False)
    xv, _, ov, rv, gv = agent_samples(D.Dataset(a.val), target_only=True)
    t_data = time.time() - t0
    print(f"{len(xtr)} training agents, {len(xv)} validation targets ({t_data:.1f} s to extract)", flush=True)
    model = MLP()
    opt = torch.optim.Adam(model.parameters(), lr=a.lr)
    sched = torch.optim.lr_scheduler.MultiStepLR(opt, [int(0.7 * a.epochs), int(0.9 * a.epochs)], 0.1)
    xt, yt = torch.from_numpy(xtr), torch.from_numpy(ytr)
    g = torch.Generator().manual_seed(a.seed)
    t1 = time.time()
    for ep in range(a.epochs):
        perm = torch.randperm(len(xt), generator=g)
        tot = 0.0
        for b in range(0, len(xt), a.batch):
            idx = perm[b : b + a.batch]
            traj, score = model(xt[idx])
            loss, _ = wta_loss(traj, score, yt[idx])
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            tot += float(loss) * len(idx)
        sched.step()
        if ep % 10 == 9 or ep == a.epochs - 1:
            print(json.dumps({"epoch": ep + 1, "loss": tot / len(xt), "val": evaluate(model, xv, ov, rv, gv)}),
                  flush=True)
    t_train = time.time() - t1
    res = {"val": evaluate(model, xv, ov, rv, gv), "train_agents": len(xtr), "val_targets": len(xv),
           "epochs": a.epochs, "train_s": t_train, "args": vars(a)}
    torch.save(model.state_dict(), os.path.join(a.out, "model.pt"))
    with open(os.path.join(a.out, "result.json"), "w") as f:
        json.dump(res, f, indent=1)
    print(json.dumps(res))


if __name__ == "__main__":
    main()
