"""How well the head's ``disp`` predicts each mode's real endpoint error (issue 12, "calibrated displacement").

For every validation scene whose target has all 30 future frames and every one of its K modes: the predicted
displacement ``disp_k`` (metres, MODEL.md 3.4) and the actual endpoint error ``FDE_k = |pred_k[T-1] - gt[T-1]|``
(world frame). Reported:

- ``spearman_all``: Spearman rank correlation of (disp, FDE) over all scene x mode pairs;
- ``spearman_within``: the mean over scenes of the Spearman correlation among the K modes of one scene (does the
  ranking order the modes right? K = 1 picks the lowest disp);
- ``spearman_top1``: over scenes, the lowest disp against the FDE of that mode (does disp tell an easy scene from a
  hard one?);
- ``top1_is_best``: how often the lowest-disp mode is also the min-FDE mode;
- by decile of the predicted disp (all pairs): mean predicted, mean actual, median actual, miss rate (FDE > 2 m);
  the reliability plot draws mean actual against mean predicted with the diagonal.

    python tools/reference/calibration.py models/av1-agents.safetensors $DATA/av1_val.tpcnd \\
        --out calib.json --plot docs/img/calibration_av1.png
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import data as D  # noqa: E402
import evaluate as E  # noqa: E402
import model as M  # noqa: E402


def rankdata(x: np.ndarray) -> np.ndarray:
    """Ranks 1..n, ties get the mean of their ranks (as scipy.stats.rankdata 'average')."""
    x = np.asarray(x, dtype=np.float64)
    order = np.argsort(x, kind="stable")
    r = np.empty(len(x), dtype=np.float64)
    xs = x[order]
    i = 0
    while i < len(x):
        j = i
        while j + 1 < len(x) and xs[j + 1] == xs[i]:
            j += 1
        r[order[i : j + 1]] = (i + j) / 2.0 + 1.0
        i = j + 1
    return r


def spearman(a: np.ndarray, b: np.ndarray) -> float:
    """Pearson correlation of the ranks; nan if either side is constant."""
    ra, rb = rankdata(a), rankdata(b)
    ra, rb = ra - ra.mean(), rb - rb.mean()
    den = float(np.sqrt((ra * ra).sum() * (rb * rb).sum()))
    return float((ra * rb).sum() / den) if den > 0 else float("nan")


def analyse(disp: np.ndarray, fde: np.ndarray, bins: int = 10) -> dict:
    """``disp``, ``fde``: [S, K] (modes sorted by disp ascending)."""
    within = [spearman(d, f) for d, f in zip(disp, fde)]
    within = [w for w in within if not np.isnan(w)]
    d_all, f_all = disp.reshape(-1), fde.reshape(-1)
    edges = np.quantile(d_all, np.linspace(0, 1, bins + 1))
    which = np.clip(np.searchsorted(edges, d_all, side="right") - 1, 0, bins - 1)
    dec = []
    for b in range(bins):
        m = which == b
        if m.any():
            dec.append({"decile": b + 1, "n": int(m.sum()), "pred_mean": float(d_all[m].mean()),
                        "actual_mean": float(f_all[m].mean()), "actual_median": float(np.median(f_all[m])),
                        "miss_rate": float((f_all[m] > 2.0).mean())})
    return {
        "pairs": int(len(d_all)),
        "scenes": int(len(disp)),
        "spearman_all": spearman(d_all, f_all),
        "spearman_within": float(np.mean(within)) if within else float("nan"),
        "spearman_top1": spearman(disp[:, 0], fde[:, 0]),
        "top1_is_best": float((fde.argmin(1) == 0).mean()),
        "mean_pred": float(d_all.mean()),
        "mean_actual": float(f_all.mean()),
        "deciles": dec,
    }


def collect(weights: str, dataset: str, limit: int = 0):
    model = M.load_weights(weights)
    ds = D.Dataset(dataset)
    n = min(len(ds), limit) if limit else len(ds)
    disp, fde = [], []
    for _, s, d, _, world, _ in E.predict(model, ds, np.arange(n), rank="disp"):
        if not s.mask[0]:
            continue
        disp.append(d[0])
        fde.append(np.linalg.norm(world[0][:, -1, :] - s.gt_world[0][-1][None, :], axis=-1))
    return np.asarray(disp), np.asarray(fde)


def plot(res: dict, path: str, title: str) -> None:
    from plotting import pyplot

    plt = pyplot()

    p = [d["pred_mean"] for d in res["deciles"]]
    a = [d["actual_mean"] for d in res["deciles"]]
    med = [d["actual_median"] for d in res["deciles"]]
    fig, ax = plt.subplots(figsize=(4.2, 4.2), dpi=80)
    hi = max(max(p), max(a)) * 1.1
    ax.plot([0, hi], [0, hi], color="0.6", lw=1, ls="--", label="perfect calibration")
    ax.plot(p, a, "o-", color="tab:red", label="mean actual FDE")
    ax.plot(p, med, "s:", color="tab:blue", ms=4, label="median actual FDE")
    ax.set_xlim(0, hi)
    ax.set_ylim(0, hi)
    ax.set_aspect("equal")
    ax.set_xlabel("predicted disp, decile mean (m)", fontsize=7)
    ax.set_ylabel("actual endpoint error (m)", fontsize=7)
    ax.set_title(f"{title}: Spearman {res['spearman_all']:.2f} (all), {res['spearman_within']:.2f} (within scene)",
                 fontsize=7)
    ax.tick_params(labelsize=6)
    ax.legend(fontsize=6, loc="upper left")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("weights")
    p.add_argument("dataset")
    p.add_argument("--limit", type=int, default=0)
    p.add_argument("--out")
    p.add_argument("--plot")
    p.add_argument("--title", default="")
    a = p.parse_args(argv)
    torch.set_num_threads(1)
    disp, fde = collect(a.weights, a.dataset, a.limit)
    res = analyse(disp, fde)
    res["weights"], res["dataset"] = a.weights, a.dataset
    txt = json.dumps(res, indent=1)
    print(txt)
    if a.out:
        with open(a.out, "w") as f:
            f.write(txt + "\n")
    if a.plot:
        plot(res, a.plot, a.title or os.path.splitext(os.path.basename(a.weights))[0])


if __name__ == "__main__":
    main()
