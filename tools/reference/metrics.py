"""Argoverse motion-forecasting metrics and the constant-velocity baseline (numpy only, no torch).

Definitions (Argoverse 1, target agent only, one value per scene then averaged over scenes):

* Predictions of a scene are ``[K, T, 2]`` with the modes ranked by the model's ``disp`` (ascending; the first mode
  is the most likely). For K' in {1, 6} only the first K' modes count.
* ``FDE_k`` = Euclidean distance of mode k's last point to the ground truth's last point; ``ADE_k`` = mean over the
  T points of the Euclidean distances.
* ``minFDE_K'`` = min over the first K' modes of ``FDE_k``; ``minADE_K'`` = ``ADE`` of the mode that attains that
  minimum FDE (the first such mode on a tie), as the Argoverse API does; ``MR_K'`` = fraction of scenes with
  ``minFDE_K' > 2.0`` m.
* With fewer than K' modes (the CV baseline has one) the available modes are used.

Constant-velocity baseline (:func:`constant_velocity`): the mean velocity over the last 5 observed steps,
``v = (p19 - p14) / 5`` per frame (frame indices, not timestamps), extrapolated one frame (0.1 s) per future frame:
``p(19 + k) = p19 + k v``, k = 1..30. If frame 14 is missing, the latest observed frame ``t0 < 14`` is used instead
(``v = (p19 - p_t0) / (19 - t0)``); if none exists, the earliest observed frame ``t0`` in 15..18; a target observed
only at t = 19 gets ``v = 0``.
"""

from __future__ import annotations

import numpy as np

MISS_THRESHOLD = 2.0
KS = (1, 6)


def displacement_errors(pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """``[K, T]`` Euclidean distances of ``pred`` [K, T, 2] to ``gt`` [T, 2]."""
    pred = np.asarray(pred, dtype=np.float64)
    gt = np.asarray(gt, dtype=np.float64)
    if pred.ndim != 3 or pred.shape[2] != 2 or gt.shape != pred.shape[1:]:
        raise ValueError(f"shapes pred {pred.shape} / gt {gt.shape} do not match [K, T, 2] / [T, 2]")
    d = pred - gt[None]
    return np.sqrt(d[..., 0] ** 2 + d[..., 1] ** 2)


def scene_metrics(pred: np.ndarray, gt: np.ndarray, ks=KS) -> dict:
    """minADE / minFDE / miss for each K' in ``ks`` for one scene (modes already ranked)."""
    err = displacement_errors(pred, gt)
    out = {}
    for k in ks:
        e = err[: min(k, len(err))]
        fde = e[:, -1]
        best = int(np.argmin(fde))  # first minimum on ties
        out[f"minFDE{k}"] = float(fde[best])
        out[f"minADE{k}"] = float(e[best].mean())
        out[f"MR{k}"] = float(fde[best] > MISS_THRESHOLD)
    return out


def aggregate(per_scene: list[dict], ks=KS) -> dict:
    """Mean of each metric over scenes, in the order minADE1, minFDE1, MR1, minADE6, minFDE6, MR6."""
    if not per_scene:
        raise ValueError("no scene to aggregate")
    out = {}
    for k in ks:
        for name in (f"minADE{k}", f"minFDE{k}", f"MR{k}"):
            out[name] = float(np.mean([m[name] for m in per_scene]))
    out["scenes"] = len(per_scene)
    return out


def evaluate(preds, gts, ks=KS) -> dict:
    """Aggregate metrics of a list of ranked predictions [K, T, 2] and ground truths [T, 2]."""
    return aggregate([scene_metrics(p, g, ks) for p, g in zip(preds, gts)], ks)


def constant_velocity(xy: np.ndarray, frames: np.ndarray, horizon: int = 30) -> np.ndarray:
    """CV forecast ``[1, horizon, 2]`` from the target's observed world points ``xy`` [n, 2] and ``frames`` [n]."""
    xy = np.asarray(xy, dtype=np.float64)
    frames = np.asarray(frames).astype(np.int64)
    now = np.nonzero(frames == 19)[0]
    if len(now) != 1:
        raise ValueError("the target is not observed exactly once at frame 19")
    p19 = xy[now[0]]
    by_frame = {int(f): xy[i] for i, f in enumerate(frames)}
    # the earliest observed frame in 14..18 (14 when observed), as tpcn-tools eval does (docs/EVAL.md)
    window = [f for f in by_frame if 14 <= f < 19]
    t0 = min(window) if window else None
    v = np.zeros(2) if t0 is None else (p19 - by_frame[t0]) / (19 - t0)
    k = np.arange(1, horizon + 1, dtype=np.float64)
    return (p19[None, :] + k[:, None] * v[None, :])[None]
