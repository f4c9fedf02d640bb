"""Train issue 19's history head on a frozen TPCN body (reference only).

The four blocks of a trained pooled-head model (``--body``, e.g. ``models/av1-agents.safetensors``) are kept as they
are; a new head (``model.HEAD_OPTIONS``: ``head_history`` 1, ``mode_scores`` 1, width ``--head``) is trained on top.
Because the body does not change, each supervised agent's head input (its pooled block-4 feature ``g``, its ordered
agent-frame history and its frame) is computed once per training scene, without augmentation, and the head is then
trained on those rows like the history MLP (``mlp_baseline.py``): batches of agents, Adam, step decay. The loss is
train.py's (``loss_fn``: best-mode smooth-L1, ``L_disp``, the score cross-entropy, the top-1 term) on the trajectory
rotated back to the scene frame, with the target weighted ``--target-weight``. The result is a whole model
(``.pt``, train.py's checkpoint layout), evaluated end to end on ``--val`` with evaluate.py's code.

    python tools/reference/train_head.py --body models/av1-agents.safetensors --data $DATA/av1_train.tpcnd \\
        --val $DATA/av1_val.tpcnd --out $RUNS/head --epochs 40
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import replace

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import data as D  # noqa: E402
import evaluate as EV  # noqa: E402
import metrics  # noqa: E402
import model as M  # noqa: E402
import stability as S  # noqa: E402
import train as TR  # noqa: E402


def mirrored(sc: D.Scene) -> D.Scene:
    """``sc`` reflected across the world x axis (y -> -y, observed and future points): the same traffic driven
    on the other side, a left turn becoming a right turn."""
    flip = np.array([1.0, -1.0])
    return replace(sc, xy=sc.xy * flip, future_xy=sc.future_xy * flip)


@torch.no_grad()
def head_rows(body: M.TPCN, ds: D.Dataset, batch: int = 16, noise: float = 0.0, seed: int = 0,
              mirror: bool = False) -> dict:
    """Every supervised agent of ``ds`` (all 30 future frames): pooled feature, history, frame, local ground truth.
    With ``noise`` > 0 every observed coordinate is first moved by Gaussian noise of that std (m; the target's t = 19
    point too, so the frame moves with it), so that the head learns which changes of its inputs are noise. With
    ``mirror`` each scene is reflected first (``mirrored``): the body sees the reflected scene, so the rows are new
    inputs with their own ground truth, not a transform of the unreflected rows."""
    rng = np.random.default_rng(seed)
    cols = {"g": [], "hist": [], "rot": [], "gt": [], "is_target": [], "slots": [], "valid": []}
    for a in range(0, len(ds), batch):
        scenes = [ds.scene(i) for i in range(a, min(a + batch, len(ds)))]
        if mirror:
            scenes = [mirrored(sc) for sc in scenes]
        if noise > 0:
            scenes = [replace(sc, xy=sc.xy + rng.normal(0.0, noise, size=sc.xy.shape)) for sc in scenes]
        samples = [D.make_sample(sc) for sc in scenes]
        x = M.collate([s.inp for s in samples])
        f = x["features"]
        for blk, geo in zip(body.blocks, body.geometry(x)):
            _, f = blk(f, x, geo)
        g = M.scatter_mean(f, x["instance"], x["n_instances"])[x["agent_instance"]]
        mask = np.concatenate([s.mask for s in samples])
        sl, va = M.frame_slots(f, x, body.cfg["history"])
        cols["slots"].append(sl.numpy()[mask].astype(np.float16))
        cols["valid"].append(va.numpy()[mask])
        cols["g"].append(g.numpy()[mask])
        cols["hist"].append(x["history"].numpy()[mask])
        cols["rot"].append(x["head_rot"].numpy()[mask])
        cols["gt"].append(np.concatenate([s.gt for s in samples])[mask])
        cols["is_target"].append(np.concatenate([s.is_target for s in samples])[mask])
    return {k: torch.from_numpy(np.concatenate(v)) for k, v in cols.items()}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--body", required=True, help="trained pooled-head model whose blocks are kept (.safetensors/.pt)")
    p.add_argument("--data", required=True)
    p.add_argument("--val", required=True)
    p.add_argument("--out", required=True)
    p.add_argument("--head", type=int, default=256, help="head width H")
    p.add_argument("--frames", type=int, default=0, help="head_frames Cf: per-frame block-4 features (0: off)")
    p.add_argument("--epochs", type=int, default=40)
    p.add_argument("--batch", type=int, default=128, help="agents per step")
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--milestones", default="0.7,0.9")
    p.add_argument("--target-weight", type=float, default=4.0)
    p.add_argument("--top1-weight", type=float, default=0.5)
    p.add_argument("--score-weight", type=float, default=1.0)
    p.add_argument("--cache", help="file for the head rows of --data (computed once, then read back)")
    p.add_argument("--noisy-copies", type=int, default=0,
                   help="also train on this many copies of --data with Gaussian position noise (--noise-std)")
    p.add_argument("--noise-std", type=float, default=0.05, help="std of the copies' position noise, m")
    p.add_argument("--mirror", action="store_true",
                   help="also train on the reflected copy (y -> -y) of --data and of each noisy copy")
    p.add_argument("--body-rows", choices=["f32", "int8", "both"], default="f32",
                   help="rows from the f32 body, from the body fake-quantized as the int8 core rounds it (qat.py; "
                        "activation ranges from --data's first 256 scenes), or both")
    p.add_argument("--no-pooled", action="store_true", help="zero the pooled feature (history only: an ablation)")
    p.add_argument("--weight-decay", type=float, default=0.0, help="AdamW's decoupled weight decay (0: Adam)")
    p.add_argument("--swa-from", type=float, default=0.0,
                   help="average the head's weights over the epochs after this fraction of --epochs (0: the last)")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--threads", type=int, default=1)
    a = p.parse_args(argv)
    torch.set_num_threads(a.threads)
    torch.manual_seed(a.seed)
    M.fast_malloc()
    os.makedirs(a.out, exist_ok=True)
    body = M.load_weights(a.body)
    over = {k: v for k, v in body.cfg.items() if k not in ("version", "in_features")}
    over.update(head=a.head, head_history=1, mode_scores=1, head_frames=a.frames)
    cfg = M.make_config(**over)
    net = M.TPCN(cfg)
    sd = net.state_dict()
    for k, v in body.state_dict().items():
        if k.startswith("blocks."):
            sd[k].copy_(v)
    for prm in net.blocks.parameters():
        prm.requires_grad_(False)
    t0 = time.time()
    sets = [(0.0, 0, False)] + ([(0.0, 0, True)] if a.mirror else [])
    for c in range(a.noisy_copies):
        sets.append((a.noise_std, c, False))
        if a.mirror:
            sets.append((a.noise_std, c, True))
    bodies = {"f32": [False], "int8": [True], "both": [False, True]}[a.body_rows]
    fq_body = None
    rows = None
    for fq in bodies:
        if fq and fq_body is None:  # the blocks rounded as the int8 core rounds them (stability.fake_quantized)
            fq_body = S.fake_quantized(M.load_weights(a.body), "body", a.data)
        for std, c, mirror in sets:
            name = (f".noise{std}.{c}" if std > 0 else "") + (".mirror" if mirror else "") + (".fq" if fq else "")
            path = f"{a.cache}{name}" if a.cache else None
            if path and os.path.exists(path):
                more = torch.load(path)
            else:
                more = head_rows(fq_body if fq else body, D.Dataset(a.data), noise=std, seed=c + 1, mirror=mirror)
                if path:
                    torch.save(more, path)
            rows = more if rows is None else {k: torch.cat([rows[k], more[k]]) for k in rows}
    M.ACT_HOOK = None  # the head trains in f32
    if a.no_pooled:
        rows["g"] = torch.zeros_like(rows["g"])
    n = len(rows["g"])
    print(f"{n} supervised training agents ({int(rows['is_target'].sum())} targets), {time.time() - t0:.0f} s",
          flush=True)
    opt = torch.optim.AdamW(net.head.parameters(), lr=a.lr, weight_decay=a.weight_decay)
    swa_from = int(a.swa_from * a.epochs) if a.swa_from > 0 else a.epochs
    swa, swa_n = None, 0
    miles = [int(float(m) * a.epochs) for m in a.milestones.split(",") if m]
    sched = torch.optim.lr_scheduler.MultiStepLR(opt, miles, 0.1)
    gen = torch.Generator().manual_seed(a.seed)
    log = open(os.path.join(a.out, "log.jsonl"), "a")
    net.head.train()
    for ep in range(a.epochs):
        perm = torch.randperm(n, generator=gen)
        tot = 0.0
        for b in range(0, n, a.batch):
            i = perm[b : b + a.batch]
            slots = (rows["slots"][i].float(), rows["valid"][i]) if a.frames else None
            traj, disp, score = net.head(rows["g"][i], rows["hist"][i], slots)
            loss, _, _ = TR.loss_fn(M.agent_to_local(traj, rows["rot"][i]), disp, rows["gt"][i],
                                    torch.ones(len(i), dtype=torch.bool), rows["is_target"][i], a.target_weight,
                                    top1_weight=a.top1_weight, score=score, score_weight=a.score_weight)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            tot += float(loss) * len(i)
        sched.step()
        if ep + 1 > swa_from:  # the running mean of the head's weights at the end of each epoch from there on
            cur = {k: v.detach().clone() for k, v in net.head.state_dict().items()}
            swa_n += 1
            swa = cur if swa is None else {k: swa[k] + (cur[k] - swa[k]) / swa_n for k in swa}
        rec = {"epoch": ep + 1, "loss": tot / n, "wall_s": time.time() - t0}
        print(json.dumps(rec), flush=True)
        log.write(json.dumps(rec) + "\n")
        log.flush()
    if swa is not None:
        net.head.load_state_dict(swa)
    net.eval()
    if a.no_pooled:  # the columns that read g never saw a non-zero input: make the end-to-end model ignore g too
        with torch.no_grad():
            net.head.fc1.weight[:, : cfg["width"]] = 0.0
    ck = os.path.join(a.out, "last.pt")
    torch.save({"model": net.state_dict(), "config": cfg, "config_json": json.dumps(cfg), "ablate": [],
                "state": {"step": 0, "epoch": a.epochs, "wall_s": time.time() - t0}, "args": vars(a)}, ck)
    res = {"args": vars(a), "train_agents": n}
    for rank in ("score", "disp"):
        r = EV.run(ck, a.val, rank=rank)
        res[rank] = {k: r[k] for k in ("model", "top_is_best", "calibration") if k in r}
    with open(os.path.join(a.out, "result.json"), "w") as f:
        json.dump(res, f, indent=1)
    print(json.dumps({k: res[k]["model"] for k in ("score", "disp")}), flush=True)


if __name__ == "__main__":
    main()
