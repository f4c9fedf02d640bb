"""Stability of a model's forecast under tiny input changes (issue 19), f32 reference.

Every observed input coordinate (x and y of every point of every instance, world metres) is moved by independent
uniform noise in ``[-MM, +MM]`` millimetres; the scene is forecast again and compared with the unperturbed forecast
of the same model (target agent only, modes ranked by ``disp`` as the core ranks them, MODEL.md 3.4, or with
``--rank score`` by the mode scores where the model has them). Per draw:

* ``top_move``: distance between the old and the new top-ranked mode's endpoint (m);
* ``set_move``: symmetric Hausdorff distance between the old and the new set of K mode endpoints (m);
* ``top_change``: the new top mode's endpoint lies nearer another old mode's endpoint than the old top mode's.

Reported: mean and p99 of the two distances, and the fraction of draws whose top mode changed.

Where the noise comes from (ACCURACY.md, "Stability"): ``--fake-quant head|body|all`` rounds that part's weights and
activations as the int8 core does (``qat.py``: per-channel int8 weights, per-tensor uint8 activations with ranges
observed on 256 training scenes, ``--calib``), ``--quantize-inputs 2,3:0.083`` rounds those input feature columns
to that step (int8, clamped to +-127 steps) before the network; ``--freeze frames,geometry`` replays the
unperturbed forecast's discrete decisions (headings, ball-query lists, voxels: class ``Frozen``), so that what is
left is the network's own amplification of the noise.

    python tools/reference/stability.py models/av1-agents.safetensors $DATA/av1_val.tpcnd --scenes 200 \\
        --draws 8 --mm 1
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from dataclasses import replace

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import data as D  # noqa: E402
import model as M  # noqa: E402
import qat as Q  # noqa: E402


def endpoints(model, scenes: list, rank: str = "disp") -> np.ndarray:
    """Ranked target mode endpoints [S, K, 2] (world) of each scene; ``rank`` ``disp`` or ``score``."""
    samples = [D.make_sample(s, model.cfg["crop"]) for s in scenes]
    x = M.collate([s.inp for s in samples])
    with torch.no_grad():
        out = model.run(x)
    traj, disp = out["traj"].numpy(), out["disp"].numpy()
    score = out["score"].numpy() if out["score"] is not None and rank == "score" else None
    res, off = [], 0
    for s in samples:
        n = len(s.inp.agent_instance)
        sc = score[off : off + n] if score is not None else None
        _, _, world, _ = M.postprocess(traj[off : off + n], disp[off : off + n], s.inp, sc)
        res.append(world[0, :, -1])
        off += n
    return np.stack(res)


def compare(old: np.ndarray, new: np.ndarray) -> tuple[float, float, bool]:
    """(top_move, set_move, top_change) of one draw: ``old``, ``new`` [K, 2] ranked endpoints."""
    top = float(np.linalg.norm(new[0] - old[0]))
    d = np.linalg.norm(old[:, None, :] - new[None, :, :], axis=-1)  # [K old, K new]
    haus = float(max(d.min(1).max(), d.min(0).max()))
    return top, haus, bool(np.argmin(d[:, 0]) != 0)


def fake_quantized(model, part: str, calib: str, n: int = 256, bits: int = 8):
    """``model`` with ``part`` (``head``, ``body`` or ``all``) fake-quantized as the int8 core rounds it: the weights
    in place (``qat.fake_quant_weight``), the activations by a ``qat.ActQuant`` hook limited to that part, its
    ranges the largest values over the first ``n`` scenes of ``calib`` (then frozen)."""
    head = {id(m) for m in model.head.modules()}

    def in_part(is_head: bool) -> bool:
        return part == "all" or is_head == (part == "head")

    class Part(Q.ActQuant):
        def __call__(self, mod, tag, x):
            return super().__call__(mod, tag, x) if in_part(id(mod) in head) else x

    Part(decay=1.0, bits=bits).install()
    with torch.no_grad():
        for name, p in model.named_parameters():
            if name.endswith(".weight") and in_part(name.startswith("head.")):
                p.copy_(Q.fake_quant_weight(name, p))
    ds = D.Dataset(calib)
    model.train()  # the hook observes ranges in training mode only
    with torch.no_grad():
        for a in range(0, min(n, len(ds)), 16):
            batch = [D.make_sample(ds.scene(i), model.cfg["crop"]) for i in range(a, min(a + 16, n, len(ds)))]
            model.run(M.collate([s.inp for s in batch]))
    return model.eval()


def quantize_inputs(spec: str) -> None:
    """``COLS:STEP`` (e.g. ``2,3:0.083``): from now on ``model.preprocess`` rounds those input feature columns to
    multiples of STEP, clamped to +-127 steps (the int8 core's input grid)."""
    cols, step = spec.split(":")
    cols, step = [int(c) for c in cols.split(",")], float(step)
    plain = M.preprocess

    def rounded(scene, crop: float = 48.0):
        inp = plain(scene, crop)
        f = inp.features.copy()
        f[:, cols] = np.clip(np.round(f[:, cols] / step), -127, 127) * step
        return replace(inp, features=f)

    M.preprocess = rounded


class Frozen:
    """``--freeze``: the discrete decisions of the unperturbed forecast replayed in the perturbed ones, each
    recomputed from the perturbed coordinates where it is continuous, so that what is left is how much the network
    itself amplifies the noise. ``frames``: the scene frame's and every forecast agent's heading point (the first
    earlier point at least 0.5 m from the anchor: MODEL.md section 2) kept by index, the heading then taken from the
    perturbed points; ``geometry``: every block's ball-query neighbour lists and voxel of each point kept, the
    offsets (neighbour offsets, in-voxel embedding ``2 (q - floor) - 1``) from the perturbed positions (``balls``:
    the neighbour lists only, ``voxels``: the voxels only); ``body``:
    the head's pooled input ``g`` (the four blocks' output) kept, so that only the head's own inputs (the history)
    move. Scenes are
    forecast one at a time; a perturbed scene whose points differ in number (a point crossing the crop edge) runs
    unfrozen, is counted (``unfrozen``) and left out of the figures."""

    def __init__(self, what: set):
        self.what = what
        self.record = True
        self.log: list = []  # per preprocess call: (scene frame index, [agent heading indices])
        self.at = 0
        self.geo = None  # the unperturbed scene's (geometry, floors per block)
        self.unfrozen = 0
        self.miss = False  # the current draw could not be frozen
        plain_rot, plain_frames, plain_geo = M.rotation_of, M.agent_frames, M.TPCN.geometry
        me = self

        def rotation_of(xy, frames):
            k = heading_index(xy, frames)
            if "frames" in me.what:
                if me.record:
                    me.log.append([k, None])
                else:
                    k = me.log[me.at][0]
            o = np.asarray(xy[int(np.nonzero(frames == M.NOW)[0][0])], dtype=np.float64)
            if k is None:
                return o, np.array([1.0, 0.0])
            h = o - xy[k]
            n = np.sqrt(h[0] * h[0] + h[1] * h[1])
            out = o, np.array([h[0] / n, h[1] / n], dtype=np.float64)
            if me.record:
                ref = plain_rot(xy, frames)
                assert np.array_equal(out[1], ref[1]), "the frozen scene frame must reproduce rotation_of"
            return out

        def agent_frames(points, frames, history=20):
            if "frames" not in me.what:
                return plain_frames(points, frames, history)
            if me.record:
                rot, hist = plain_frames(points, frames, history)
                me.log[-1][1] = [agent_heading_index(p) for p in points]
                return rot, hist
            ks = me.log[me.at][1]
            me.at += 1
            rot, hist = plain_frames(points, frames, history)
            if len(ks) != len(points):
                me.miss = True
                return rot, hist
            for a, (p, k) in enumerate(zip(points, ks)):
                p = p.astype(np.float32)
                c, s_ = np.float32(1.0), np.float32(0.0)
                if k is not None and k < len(p):
                    h = p[-1] - p[k]
                    n = np.sqrt(h[0] * h[0] + h[1] * h[1], dtype=np.float32)
                    c, s_ = h[0] / n, h[1] / n
                rot[a] = (c, s_)
                d = p - p[-1][None, :]
                fr = frames[a]
                ok = (fr >= 0) & (fr < history)
                hist[a, fr[ok], 0] = ((c * d[:, 0] + s_ * d[:, 1]) / np.float32(M.HIST_SCALE))[ok]
                hist[a, fr[ok], 1] = ((-s_ * d[:, 0] + c * d[:, 1]) / np.float32(M.HIST_SCALE))[ok]
            return rot, hist

        def geometry(model, x):
            geo = plain_geo(model, x)
            keep_balls = bool(me.what & {"geometry", "balls"})
            keep_voxels = bool(me.what & {"geometry", "voxels"})
            if not (keep_balls or keep_voxels):
                return geo
            if keep_voxels and model.cfg.get("soft_voxels", 0):
                raise SystemExit("--freeze geometry or voxels: not for a soft_voxels model (balls is)")
            floors = [torch.floor(M._div(x["positions"], blk.voxel_size)) for blk in model.blocks]
            if me.record:
                me.geo = (geo, floors)
                return geo
            (g0, f0) = me.geo
            if x["positions"].shape != f0[0].shape:
                me.miss = True
                return geo
            out = []
            for blk, old, now, fl in zip(model.blocks, g0, geo, f0):
                nbr = old[0] if keep_balls else now[0]
                if keep_voxels:
                    q = M._div(x["positions"], blk.voxel_size)
                    out.append((nbr, old[1], old[2], 2.0 * (q - fl) - 1.0))
                else:
                    out.append((nbr, *now[1:]))
            return out

        M.rotation_of, M.agent_frames, M.TPCN.geometry = rotation_of, agent_frames, geometry
        plain_head = M.Head.forward
        self.g = None

        def head_forward(head, g, hist=None, slots=None):
            if "body" in me.what:
                if me.record:
                    me.g = g
                elif me.g is not None and me.g.shape == g.shape:
                    g = me.g
                else:
                    me.miss = True
            return plain_head(head, g, hist, slots)

        if "body" in self.what:
            M.Head.forward = head_forward


def heading_index(xy: np.ndarray, frames: np.ndarray):
    """Index of the scene frame's heading point (``model.rotation_of``'s rule), or None."""
    o = xy[int(np.nonzero(frames == M.NOW)[0][0])]
    for k in sorted((k for k in range(len(frames)) if frames[k] < M.NOW), key=lambda k: -int(frames[k])):
        d = o - xy[k]
        if np.sqrt(d[0] * d[0] + d[1] * d[1]) >= 0.5:
            return k
    return None


def agent_heading_index(p: np.ndarray):
    """Index of an agent's heading point (``model.agent_frames``'s rule, f32), or None."""
    p = p.astype(np.float32)
    for k in range(len(p) - 2, -1, -1):
        h = p[-1] - p[k]
        if np.sqrt(h[0] * h[0] + h[1] * h[1], dtype=np.float32) >= np.float32(0.5):
            return k
    return None


def run(weights: str, dataset: str, scenes: int, draws: int, mm: float, seed: int = 0, rank: str = "disp",
        fake_quant: str = "", calib: str = "", act_bits: int = 8, freeze: str = "") -> dict:
    model = M.load_weights(weights)
    if fake_quant:
        model = fake_quantized(model, fake_quant, calib, bits=act_bits)
    ds = D.Dataset(dataset)
    base = [ds.scene(i) for i in range(min(scenes, len(ds)))]
    base = [s for s in base if D.make_sample(s, model.cfg["crop"]).mask[0]]
    rng = np.random.default_rng(seed)
    tops, sets, changes = [], [], []
    moved = [[replace(s, xy=s.xy + rng.uniform(-mm * 1e-3, mm * 1e-3, size=s.xy.shape)) for s in base]
             for _ in range(draws)]
    fz = Frozen(set(freeze.split(","))) if freeze else None
    if fz is None:
        old = endpoints(model, base, rank)
        new = [endpoints(model, m, rank) for m in moved]
        pairs = [(old[k], new[d][k]) for d in range(draws) for k in range(len(base))]
    else:  # one scene at a time: its decisions recorded, then replayed in each of its draws
        pairs = []
        for k, sc in enumerate(base):
            fz.record, fz.log, fz.at = True, [], 0
            old = endpoints(model, [sc], rank)[0]
            fz.record = False
            for d in range(draws):
                fz.at, fz.miss = 0, False
                new = endpoints(model, [moved[d][k]], rank)[0]
                if fz.miss:
                    fz.unfrozen += 1
                else:
                    pairs.append((old, new))
    for o, n in pairs:
        t, h, c = compare(o, n)
        tops.append(t)
        sets.append(h)
        changes.append(c)
    return {
        "weights": weights, "dataset": dataset, "scenes": len(base), "draws": draws, "mm": mm, "rank": rank,
        "fake_quant": fake_quant, "act_bits": act_bits if fake_quant else None,
        "top_move_mean": float(np.mean(tops)), "top_move_p99": float(np.quantile(tops, 0.99)),
        "set_move_mean": float(np.mean(sets)), "set_move_p99": float(np.quantile(sets, 0.99)),
        "top_change": float(np.mean(changes)),
        "freeze": freeze or None, "unfrozen": fz.unfrozen if fz else None,
    }


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("weights")
    p.add_argument("dataset")
    p.add_argument("--scenes", type=int, default=200, help="first N scenes (those whose target has a full future)")
    p.add_argument("--draws", type=int, default=8)
    p.add_argument("--mm", type=float, default=1.0, help="half width of the uniform noise, millimetres")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--rank", choices=["disp", "score"], default="disp",
                   help="rank the modes by disp (the core's rule) or by the mode scores")
    p.add_argument("--fake-quant", choices=["head", "body", "all"], help="round that part as the int8 core does")
    p.add_argument("--calib", help="dataset whose first 256 scenes give --fake-quant its activation ranges")
    p.add_argument("--act-bits", type=int, choices=[8, 12], default=8,
                   help="--fake-quant: activation bits (the converter's --act-bits; the shipped model has 12)")
    p.add_argument("--quantize-inputs", help="COLS:STEP, e.g. 2,3:0.083: round those input features to that step")
    p.add_argument("--freeze", help="frames, geometry (balls, voxels), body or a comma list: replay the "
                   "unperturbed forecast's discrete decisions (class Frozen), to measure what the network itself "
                   "amplifies")
    p.add_argument("--threads", type=int, default=1)
    a = p.parse_args(argv)
    torch.set_num_threads(a.threads)
    if a.fake_quant and not a.calib:
        p.error("--fake-quant needs --calib (e.g. the train split)")
    if a.quantize_inputs:
        quantize_inputs(a.quantize_inputs)
    out = run(a.weights, a.dataset, a.scenes, a.draws, a.mm, a.seed, a.rank, a.fake_quant or "", a.calib or "",
              a.act_bits, a.freeze or "")
    print(json.dumps(dict(out, quantize_inputs=a.quantize_inputs or "")))


if __name__ == "__main__":
    main()
