"""A checkpoint (``.pt``) or exported model (``.safetensors``) on a dataset -> the six Argoverse metrics + CV.

Target agent only, world frame, scenes whose target has all 30 future frames (others are counted as skipped).
Metric definitions and the CV baseline: metrics.py.

    python tools/reference/evaluate.py models/av1-agents.safetensors $DATA/av1_val.tpcnd --out av1.json
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import data as D  # noqa: E402
import metrics  # noqa: E402
import model as M  # noqa: E402


@torch.no_grad()
def predict(model, ds, indices, batch=16, device="cpu", rank="auto"):
    """Yield (scene index, Sample, disp_sorted [A,K], traj_local [A,K,T,2], traj_world [A,K,T,2], prob [A,K]) per
    scene. ``rank``: ``auto`` (by the mode scores where the model has them, else by disp), ``disp`` or ``score``;
    ``prob`` is the softmax of the scores in the same order (None without scores)."""
    crop = model.cfg["crop"]
    for a in range(0, len(indices), batch):
        idx = [int(i) for i in indices[a : a + batch]]
        samples = [D.make_sample(ds.scene(i), crop) for i in idx]
        x = M.collate([s.inp for s in samples], device)
        out = model.run(x)
        traj, disp = out["traj"].cpu().numpy(), out["disp"].cpu().numpy()
        score = out["score"].cpu().numpy() if out["score"] is not None else None
        off = 0
        for i, s in zip(idx, samples):
            n = len(s.inp.agent_instance)
            sc = score[off : off + n] if score is not None else None
            d, loc, world, order = M.postprocess(traj[off : off + n], disp[off : off + n], s.inp,
                                                 sc if rank != "disp" else None)
            prob = None
            if sc is not None:
                e = np.exp(sc - sc.max(1, keepdims=True))
                prob = np.take_along_axis(e / e.sum(1, keepdims=True), order, 1)
            off += n
            yield i, s, d, loc, world, prob


def calibration(probs: list, preds: list, gts: list, bins: int = 10) -> dict:
    """Calibration of "this mode is the best of the K" (the lowest endpoint error): every mode of every scene is one
    forecast with its probability; reliability bins of equal width; ECE = sum over bins of (bin share) x |mean
    probability - frequency|. Also how often the top-ranked mode is the best one."""
    p_all, hit_all, top = [], [], 0
    for p, w, g in zip(probs, preds, gts):
        fde = np.linalg.norm(w[:, -1] - g[-1][None], axis=1)
        best = int(np.argmin(fde))
        hit = np.zeros(len(p))
        hit[best] = 1.0
        p_all.append(p)
        hit_all.append(hit)
        top += int(best == 0)
    p_all, hit_all = np.concatenate(p_all), np.concatenate(hit_all)
    edges = np.linspace(0, 1, bins + 1)
    b = np.clip(np.digitize(p_all, edges) - 1, 0, bins - 1)
    rows, ece = [], 0.0
    for k in range(bins):
        m = b == k
        if not m.any():
            continue
        conf, freq = float(p_all[m].mean()), float(hit_all[m].mean())
        ece += m.mean() * abs(conf - freq)
        rows.append({"lo": float(edges[k]), "hi": float(edges[k + 1]), "n": int(m.sum()), "mean_prob": conf,
                     "freq_best": freq})
    return {"ece": float(ece), "top_is_best": top / len(probs), "bins": rows}


def plot_reliability(cal: dict, path: str, title: str) -> None:
    """Reliability diagram of :func:`calibration`: bin mean probability against the fraction of best modes, with
    each bin's count."""
    from plotting import pyplot

    plt = pyplot()
    b = cal["bins"]
    fig, ax = plt.subplots(figsize=(4.2, 4.2), dpi=80)
    ax.plot([0, 1], [0, 1], color="0.6", lw=1, ls="--", label="perfect calibration")
    ax.plot([x["mean_prob"] for x in b], [x["freq_best"] for x in b], "o-", color="tab:red", label=title)
    for x in b:
        ax.annotate(str(x["n"]), (x["mean_prob"], x["freq_best"]), fontsize=6, xytext=(3, -8),
                    textcoords="offset points")
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1)
    ax.set_aspect("equal")
    ax.set_xlabel("predicted probability of a mode (bin mean)", fontsize=7)
    ax.set_ylabel("fraction of those modes that were the best of the K", fontsize=7)
    ax.set_title(f"ECE {cal['ece']:.3f} (bin counts beside the points)", fontsize=8)
    ax.tick_params(labelsize=6)
    ax.legend(fontsize=6, loc="upper left")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def top_is_best(preds: list, gts: list) -> float:
    """Fraction of scenes whose first-ranked mode has the lowest endpoint error of the K."""
    hits = [int(np.argmin(np.linalg.norm(w[:, -1] - g[-1][None], axis=1)) == 0) for w, g in zip(preds, gts)]
    return float(np.mean(hits))


def run(weights, dataset, batch=16, device="cpu", limit=0, plot_dir=None, plot_n=0, rank="auto"):
    model = M.load_weights(weights, device)
    ds = D.Dataset(dataset)
    n = min(len(ds), limit) if limit else len(ds)
    preds, cvs, gts, probs, skipped = [], [], [], [], 0
    plots = []
    t0 = time.time()
    for i, s, d, loc, world, prob in predict(model, ds, np.arange(n), batch, device, rank):
        if not s.mask[0]:
            skipped += 1
            continue
        sc = ds.scene(i)
        txy, tfr = sc.observed_of(sc.target())
        preds.append(world[0])
        if prob is not None:
            probs.append(prob[0])
        cvs.append(metrics.constant_velocity(txy, tfr, model.cfg["horizon"]))
        gts.append(s.gt_world[0])
        if plot_dir and len(plots) < plot_n:
            plots.append((i, sc, world[0], s.gt_world[0], d[0]))
    wall = time.time() - t0
    res = {
        "weights": str(weights),
        "dataset": str(dataset),
        "config": model.cfg,
        "scenes": len(preds),
        "skipped_no_full_future": skipped,
        "rank": rank,
        "model": metrics.evaluate(preds, gts),
        "top_is_best": top_is_best(preds, gts),
        "cv": metrics.evaluate(cvs, gts),
        "wall_s": round(wall, 2),
    }
    if probs:
        res["calibration"] = calibration(probs, preds, gts)
    if plot_dir:
        os.makedirs(plot_dir, exist_ok=True)
        stem = os.path.splitext(os.path.basename(str(weights)))[0]
        for i, sc, w, g, d in plots:
            plot_scene(sc, w, g, d, os.path.join(plot_dir, f"{stem}_scene{i}.png"))
    return res


def plot_scene(sc, world, gt, disp, path):
    """History of every agent, lanes, the 6 ranked predictions of the target and its ground truth."""
    from plotting import pyplot

    plt = pyplot()

    ti = sc.target()
    txy, tfr = sc.observed_of(ti)
    o = txy[tfr == 19][0]  # plot in world axes shifted to the target's t = 19 position
    txy, gt, world = txy - o, gt - o, world - o
    fig, ax = plt.subplots(figsize=(4.2, 4.2), dpi=80)
    for i in range(len(sc.kind)):
        xy, _ = sc.observed_of(i)
        xy = xy - o
        if sc.kind[i] == M.KIND_LANE:
            ax.plot(xy[:, 0], xy[:, 1], color="0.8", lw=0.8, zorder=1)
        elif i != ti:
            ax.plot(xy[:, 0], xy[:, 1], color="tab:blue", lw=1.0, alpha=0.6, zorder=2)
    ax.plot(txy[:, 0], txy[:, 1], color="k", lw=2, zorder=3, label="target history")
    ax.plot(gt[:, 0], gt[:, 1], color="tab:green", lw=2, zorder=4, label="ground truth")
    for k in range(len(world)):
        ax.plot(world[k, :, 0], world[k, :, 1], color="tab:red", lw=2.0 if k == 0 else 1.0,
                alpha=1.0 if k == 0 else 0.6, zorder=5, label="predictions (by disp)" if k == 0 else None)
    pts = np.concatenate([txy, gt, world.reshape(-1, 2)])
    c = (pts.max(0) + pts.min(0)) / 2
    half = max(15.0, float((pts.max(0) - pts.min(0)).max()) / 2 + 5)
    ax.set_xlim(c[0] - half, c[0] + half)
    ax.set_ylim(c[1] - half, c[1] + half)
    ax.set_aspect("equal")
    ax.set_title(f"scene id {sc.id}: 6 modes (thick: lowest disp, {disp[0]:.2f} m)", fontsize=8)
    ax.set_xlabel("world x - target x at t=19 (m)", fontsize=7)
    ax.set_ylabel("world y - target y at t=19 (m)", fontsize=7)
    ax.tick_params(labelsize=6)
    ax.legend(fontsize=6, loc="best")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("weights", help="train.py checkpoint (.pt) or exported .safetensors")
    p.add_argument("dataset", help=".tpcnd file")
    p.add_argument("--batch", type=int, default=16)
    p.add_argument("--device", choices=["cpu", "cuda"], default="cpu")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--limit", type=int, default=0, help="first N scenes only")
    p.add_argument("--out", help="write the JSON here too")
    p.add_argument("--plot-dir", help="write PNG plots of the first --plot-n scenes here")
    p.add_argument("--plot-n", type=int, default=4)
    p.add_argument("--reliability-plot", help="for a model with mode scores: write its reliability diagram (PNG)")
    p.add_argument("--rank", choices=["auto", "disp", "score"], default="disp",
                   help="mode order: by disp (MODEL.md 3.4, what the core does), by the mode scores, or auto (the "
                        "scores where the model has them)")
    a = p.parse_args(argv)
    torch.set_num_threads(a.threads)
    res = run(a.weights, a.dataset, a.batch, a.device, a.limit, a.plot_dir, a.plot_n, a.rank)
    if a.reliability_plot:
        if "calibration" not in res:
            raise SystemExit(f"{a.weights}: no mode scores, no reliability diagram")
        plot_reliability(res["calibration"], a.reliability_plot, os.path.basename(str(a.weights)))
    txt = json.dumps(res, indent=1)
    print(txt)
    if a.out:
        with open(a.out, "w") as f:
            f.write(txt + "\n")


if __name__ == "__main__":
    main()
