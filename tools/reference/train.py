"""Train the TPCN reference (MODEL.md section 4 loss) on a ``.tpcnd`` dataset.

Loss per supervised agent (every forecast agent with all 30 future frames, in the local frame relative to its
anchor): ``k*`` = argmin_k of the endpoint error; ``L_reg`` = smooth-L1 (beta 1) summed over x and y, averaged over
the T points of mode ``k*``; ``L_disp`` = mean over the K modes of smooth-L1(disp_k, detached endpoint error of mode
k); agent loss ``L_reg + 1.0 * L_disp``. The batch loss is the weighted mean over supervised agents with weight
``--target-weight`` (default 4) for the target and 1 for every other agent.

Optimiser: Adam, lr ``--lr`` (1e-3) multiplied by ``--gamma`` (0.1) at each of the ``--milestones`` (fractions of
the whole run: steps out of ``--epochs``, or wall time out of ``--minutes`` if that is reached first), the head's
output layers at ``--head-lr-mult`` times that. Augmentation (data.augment) unless ``--no-augment``.

Example::

    python tools/reference/train.py --data $DATA/synth_train.tpcnd --out $RUNS/synth \\
        --epochs 4 --batch 8 --threads 1 --width 32 --bottleneck 16 --temporal 16 --head 64
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
import time
from dataclasses import replace

import numpy as np
import torch
import torch.nn.functional as Fn
from tqdm import tqdm

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import data as D  # noqa: E402
import metrics  # noqa: E402
import model as M  # noqa: E402
import qat as Q  # noqa: E402


def loss_fn(traj, disp, gt, mask, is_target, target_weight: float, fmask=None, full=None, top1_weight: float = 0.0,
            rank: str = "disp", score=None, score_weight: float = 1.0):
    """MODEL.md section 4 loss; returns (total, reg, disp) as weighted means over supervised agents.

    ``fmask`` [A, T] (which future frames are known) and ``full`` [A] (all 30 known) extend it to partial futures
    (``--partial``): ``k*`` by the error at the agent's last known frame, L_reg averaged over its known frames, L_disp
    only on agents with all 30 frames (its target is the error at frame 49). Without them every supervised agent is
    fully observed and this is exactly the section 4 loss.

    ``top1_weight`` (``--top1-weight``, not the paper's): adds that weight times the same smooth-L1 regression on the
    mode that the ranking puts first (the lowest ``disp``, chosen without gradient), so that the mode a K = 1 user
    gets is trained as a hedge, not only the best of K. 0 (the default) is the section 4 loss.

    ``rank`` (``--rank``): ``disp`` (the default, the paper's displacement regression, section 4) or ``cls``, the
    paper's other ranking loss (its "loss design" table): the head's ``disp`` output is read as minus a logit and
    trained by cross-entropy towards ``k*`` (``L_cls = CE(-disp, k*)`` in place of ``L_disp``), so the ranking
    (ascending ``disp``) is the classifier's, and the output is no longer metres. An ablation of the reference only:
    the core ranks by ``disp`` either way.

    ``score`` [A, K] (the ``mode_scores`` head's logits): adds ``score_weight`` times the cross-entropy of the
    softmax over the K modes towards ``k*`` (weighted like ``L_disp``), so that the softmax is the probability that a
    mode is the best of the K; the top-1 term, when on, then follows the highest score."""
    sel = mask
    if int(sel.sum()) == 0:
        z = traj.sum() * 0.0
        return z, z.detach(), z.detach()
    tr, dp, g = traj[sel], disp[sel], gt[sel]  # [A, K, T, 2], [A, K], [A, T, 2]
    n, t_len = g.shape[0], g.shape[1]
    fm = torch.ones(n, t_len, dtype=torch.bool, device=g.device) if fmask is None else fmask[sel]
    fu = torch.ones(n, dtype=torch.bool, device=g.device) if full is None else full[sel]
    w = torch.where(is_target[sel], torch.full_like(dp[:, 0], target_weight), torch.ones_like(dp[:, 0]))
    ar = torch.arange(n, device=tr.device)
    last = (fm * torch.arange(t_len, device=g.device)[None, :]).argmax(1)  # last known frame per agent
    end = torch.linalg.norm(tr[ar, :, last, :] - g[ar, last][:, None, :], dim=-1)  # [A, K]
    kstar = torch.argmin(end, dim=1)
    fmf = fm.to(tr.dtype)

    def reg_of(mode):  # weighted mean over agents of smooth-L1 on the known frames of one mode per agent
        r = (Fn.smooth_l1_loss(tr[ar, mode], g, beta=1.0, reduction="none").sum(-1) * fmf).sum(-1) / fmf.sum(-1)
        return (w * r).sum() / w.sum()

    if rank == "cls":
        ld = Fn.cross_entropy(-dp, kstar, reduction="none")  # [A]
    else:
        ld = Fn.smooth_l1_loss(dp, end.detach(), beta=1.0, reduction="none").mean(-1)  # [A]
    reg_m = reg_of(kstar)
    sc = score[sel] if score is not None else None
    if top1_weight > 0:
        top = sc.detach().argmax(1) if sc is not None else dp.detach().argmin(1)
        reg_m = reg_m + top1_weight * reg_of(top)
    wd = w * fu.to(w.dtype)
    disp_m = (wd * ld).sum() / wd.sum().clamp_min(1e-12)
    total = reg_m + 1.0 * disp_m
    if sc is not None:
        ce = Fn.cross_entropy(sc, kstar, reduction="none")
        total = total + score_weight * (wd * ce).sum() / wd.sum().clamp_min(1e-12)
    return total, reg_m.detach(), disp_m.detach()


def batch_tensors(samples: list[D.Sample], device):
    x = M.collate([s.inp for s in samples], device)
    gt = torch.from_numpy(np.concatenate([s.gt for s in samples])).to(device)
    mask = torch.from_numpy(np.concatenate([s.mask for s in samples])).to(device)
    tgt = torch.from_numpy(np.concatenate([s.is_target for s in samples])).to(device)
    return x, gt, mask, tgt


def batch_masks(samples: list[D.Sample], device):
    """Per-frame and full-future masks of a batch (for ``--partial``)."""
    fm = torch.from_numpy(np.concatenate([s.fmask for s in samples])).to(device)
    fu = torch.from_numpy(np.concatenate([s.full for s in samples])).to(device)
    return fm, fu


def consistency_term(model, out: dict, samples: list, moved: list, device) -> torch.Tensor:
    """``--consistency``: mean change (smooth L1) of ``traj``, ``disp`` and the mode scores between the batch and its
    moved copy, over the scenes whose points and agents the noise leaves as they are (a point that crosses the crop
    edge changes them: that scene is left out)."""
    keep = [k for k, (s, m) in enumerate(zip(samples, moved))
            if len(s.inp.features) == len(m.inp.features) and len(s.gt) == len(m.gt)]
    if not keep:
        return out["traj"].new_zeros(())
    x2, *_ = batch_tensors(moved, device)
    out2 = model.run(x2)

    def rows_of(batch):  # the output rows of the kept scenes' agents in ``batch``
        first = np.concatenate([[0], np.cumsum([len(s.gt) for s in batch])])
        return torch.from_numpy(np.concatenate([np.arange(first[k], first[k + 1]) for k in keep])).to(device)

    rows, rows2 = rows_of(samples), rows_of(moved)

    def change(a, b):  # smooth L1 (beta 0.1): an agent whose heading point flips must not dominate
        return Fn.smooth_l1_loss(a[rows], b[rows2], beta=0.1)

    term = change(out["traj"], out2["traj"]) + change(out["disp"], out2["disp"])
    if out["score"] is not None:
        term = term + change(out["score"], out2["score"])
    return term


@torch.no_grad()
def quick_eval(model, ds, indices, device, batch, crop):
    """Target-only metrics (world frame) on the given scenes, no augmentation."""
    model.eval()
    preds, gts = [], []
    for a in range(0, len(indices), batch):
        samples = [D.make_sample(ds.scene(int(i)), crop) for i in indices[a : a + batch]]
        samples = [s for s in samples if s.mask[0]]
        if not samples:
            continue
        x, _, _, _ = batch_tensors(samples, device)
        out = model.run(x)
        traj, disp = out["traj"].cpu().numpy(), out["disp"].cpu().numpy()
        score = out["score"].cpu().numpy() if out["score"] is not None else None
        off = 0
        for s in samples:
            a_n = len(s.inp.agent_instance)
            sc = score[off : off + a_n] if score is not None else None
            _, _, world, _ = M.postprocess(traj[off : off + a_n], disp[off : off + a_n], s.inp, sc)
            preds.append(world[0])
            gts.append(s.gt_world[0])
            off += a_n
    model.train()
    return metrics.evaluate(preds, gts)


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", required=True, help="training dataset (.tpcnd)")
    p.add_argument("--val", help="validation dataset (.tpcnd) for the per-epoch check")
    p.add_argument("--val-scenes", type=int, default=200, help="scenes of --val used per epoch")
    p.add_argument("--out", required=True, help="run directory (checkpoints, log.jsonl)")
    p.add_argument("--resume", help="checkpoint to resume from (model, optimiser, step, RNG)")
    p.add_argument("--init", help="start from these weights (a .pt checkpoint or exported .safetensors; their config "
                   "and ablations) with a fresh optimiser and schedule: a fine-tune")
    p.add_argument("--init-partial", help="start from these weights where names and shapes allow (issue 19's head: "
                   "the blocks and the head layers that keep their shape; head.fc1 keeps its pooled columns and its "
                   "new history columns start at 0; new layers keep their initialisation), this run's config")
    p.add_argument("--head-history", type=int, default=0, help="1: the head reads each agent's ordered history in "
                   "its own frame (MODEL.md 3.4, config version 2)")
    p.add_argument("--mode-scores", type=int, default=0, help="1: a head.score layer, mode probabilities by softmax "
                   "(MODEL.md 3.4, config version 2)")
    p.add_argument("--soft-voxels", action="store_true",
                   help="the reference-only continuous voxel branch (model.REF_OPTIONS; also on an --init model)")
    p.add_argument("--consistency", type=float, default=0.0,
                   help="also run each batch with every position moved by uniform noise of +-CONSISTENCY_MM and add "
                        "this weight times the mean change (smooth L1) of the outputs (traj, disp, scores): issue 19's "
                        "stability as a training term (0: off)")
    p.add_argument("--consistency-mm", type=float, default=10.0, help="--consistency: half width of the noise, mm")
    p.add_argument("--score-weight", type=float, default=1.0, help="weight of the mode-score cross-entropy")
    p.add_argument("--qat", action="store_true",
                   help="quantization-aware training: int8 fake quantization of weights and activations (qat.py)")
    p.add_argument("--qat-decay", type=float, default=0.995,
                   help="--qat: per-step decay of each activation's running max (qat.ActQuant)")
    p.add_argument("--qat-act-bits", type=int, choices=[8, 12], default=8,
                   help="--qat: activation bits simulated (the converter's --act-bits)")
    p.add_argument("--qat-observer", choices=["max", "ema"], default="max",
                   help="--qat: activation range as a decaying running max or a moving average of batch maxima")
    p.add_argument("--epochs", type=float, default=4.0)
    p.add_argument("--batch", type=int, default=8, help="scenes per step")
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--gamma", type=float, default=0.1)
    p.add_argument("--milestones", default="0.7,0.9", help="fractions of the run where lr *= gamma")
    p.add_argument("--target-weight", type=float, default=4.0)
    p.add_argument("--head-lr-mult", type=float, default=1.0,
                   help="lr multiplier of head.traj and head.disp (their outputs are metres, up to ~60)")
    p.add_argument("--clip", type=float, default=40.0,
                   help="clip the gradient norm (0: off); typical norms are 10-40, rare outlier batches reach 1e7")
    p.add_argument("--no-augment", action="store_true")
    p.add_argument("--aug-noise", type=float, default=0.2,
                   help="std of the augmentation's position noise, m (the paper's 0.2; 0 keeps scaling and dropout only)")
    p.add_argument("--mirror", action="store_true", help="also mirror half of the scenes (augmentation; not the paper's)")
    p.add_argument("--partial", action="store_true",
                   help="also supervise agents with partial futures, on the frames they have (masked loss)")
    p.add_argument("--retarget", type=float, default=0.0,
                   help="with this probability a scene's target is swapped for a random fully observed agent "
                        "(data.retarget; issue 12's lever, not the paper's; 0: off)")
    p.add_argument("--retarget-min-move", type=float, default=0.0,
                   help="--retarget: only agents that move at least this many metres from t = 0 to t = 49")
    p.add_argument("--rank", choices=["disp", "cls"], default="disp",
                   help="ranking loss: disp = regress each mode's endpoint error (the paper's section 4); cls = "
                        "cross-entropy on -disp towards the best mode (the paper's classification variant)")
    p.add_argument("--top1-weight", type=float, default=0.0,
                   help="also regress the lowest-disp mode with this weight (K = 1 hedge; 0: the paper's loss)")
    p.add_argument("--ablate", default="",
                   help="comma list of components to remove (training-only ablations, not exportable): "
                   + ",".join(M.ABLATIONS))
    p.add_argument("--minutes", type=float, default=0.0,
                   help="wall-time budget: the run ends (and the lr milestones fall) at the earlier of --epochs and this")
    p.add_argument("--checkpoint-minutes", type=float, default=5.0)
    p.add_argument("--device", choices=["cpu", "cuda"], default="cpu")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--limit", type=int, default=0, help="use only the first N training scenes")
    for k, v in M.DEFAULT_CONFIG.items():
        if k in ("version", "in_features"):
            continue
        flag = "--" + k.replace("_", "-")
        if isinstance(v, list):
            p.add_argument(flag, default=",".join(str(x) for x in v), help=f"comma list (default {v})")
        else:
            p.add_argument(flag, type=type(v), default=v, help=f"default {v}")
    return p.parse_args(argv)


def config_from_args(a) -> dict:
    over = {}
    for k, v in M.DEFAULT_CONFIG.items():
        if k in ("version", "in_features"):
            continue
        val = getattr(a, k)
        if isinstance(v, list):
            conv = float if isinstance(v[0], float) else int
            val = [conv(x) for x in str(val).split(",") if x]
        over[k] = val
    over["head_history"], over["mode_scores"] = a.head_history, a.mode_scores
    return M.make_config(**over)


def init_partial(model: M.TPCN, path: str) -> None:
    """``--init-partial``: copy every tensor of ``path`` whose name exists in ``model`` with the same shape; where
    head.fc1 only gains the history columns (same head width), the old weight fills its leading columns and the new
    ones start at 0 (with the old head width the network then starts as the old one). Prints what was not copied."""
    src = M.load_weights(path).state_dict()
    dst = model.state_dict()
    skipped = []
    with torch.no_grad():
        for name, t in dst.items():
            s = src.get(name)
            if s is not None and s.shape == t.shape:
                t.copy_(s)
            elif name == "head.fc1.weight" and s is not None and s.shape[0] == t.shape[0] and s.shape[1] < t.shape[1]:
                t.zero_()
                t[:, : s.shape[1]].copy_(s)
            else:
                skipped.append(name)
    print(f"--init-partial {path}: new or reshaped (not copied): {skipped}", flush=True)


def save_checkpoint(path, model, opt, cfg, state, args):
    tmp = path + ".tmp"
    torch.save(
        {
            "model": model.state_dict(),
            "optim": opt.state_dict(),
            "config": cfg,
            "config_json": json.dumps(cfg),
            "state": state,
            "args": vars(args),
            "torch_rng": torch.get_rng_state(),
            "ablate": sorted(model.ablate),
        },
        tmp,
    )
    os.replace(tmp, path)


def main(argv=None):
    a = parse_args(argv)
    torch.set_num_threads(a.threads)
    M.fast_malloc()
    if a.device == "cuda" and not torch.cuda.is_available():
        raise SystemExit("--device cuda: no CUDA device")
    os.makedirs(a.out, exist_ok=True)
    ds = D.Dataset(a.data)
    val = D.Dataset(a.val) if a.val else None
    n_scenes = min(len(ds), a.limit) if a.limit else len(ds)

    if sum(map(bool, (a.resume, a.init, a.init_partial))) > 1:
        raise SystemExit("--resume, --init and --init-partial exclude each other")
    init = M.load_weights(a.init) if a.init else None
    if a.resume:
        ck = torch.load(a.resume, map_location="cpu", weights_only=False)
        cfg = ck["config"]
        state = ck["state"]
        torch.set_rng_state(ck["torch_rng"])
    else:
        cfg = init.cfg if init is not None else config_from_args(a)
        if a.soft_voxels:
            cfg = dict(cfg, soft_voxels=1)
            M.check_config(cfg)
        state = {"step": 0, "epoch": 0, "order": None, "pos": 0, "wall_s": 0.0, "history": []}
        torch.manual_seed(a.seed)
    ablate = ck.get("ablate", []) if a.resume else [x for x in a.ablate.split(",") if x]
    if init is not None:
        ablate = sorted(init.ablate)
    model = M.TPCN(cfg, ablate=ablate).to(a.device)
    if init is not None:
        model.load_state_dict(init.state_dict())
    if a.init_partial:
        init_partial(model, a.init_partial)
    outs = ("head.traj.", "head.disp.", "head.score.")
    head_out = [p for n, p in model.named_parameters() if n.startswith(outs)]
    rest = [p for n, p in model.named_parameters() if not n.startswith(outs)]
    opt = torch.optim.Adam([{"params": rest, "mult": 1.0}, {"params": head_out, "mult": a.head_lr_mult}], lr=a.lr)
    if a.resume:
        model.load_state_dict(ck["model"])
        opt.load_state_dict(ck["optim"])
    with open(os.path.join(a.out, "config.json"), "w") as f:
        json.dump(cfg, f, indent=1)

    steps_per_epoch = (n_scenes + a.batch - 1) // a.batch
    total_steps = int(round(a.epochs * steps_per_epoch))
    miles = [float(m) for m in a.milestones.split(",") if m]

    def progress() -> float:
        # fraction of the run done: by steps, or by wall time where --minutes is given (whichever is further)
        p = state["step"] / max(total_steps, 1)
        if a.minutes > 0:
            p = max(p, (time.time() - t_start) / (60.0 * a.minutes))
        return p

    n_params = sum(p.numel() for p in model.parameters())
    print(f"config {json.dumps(cfg)} ablate {sorted(model.ablate)}\nparameters {n_params}, {n_scenes} scenes, {total_steps} steps", flush=True)
    log = open(os.path.join(a.out, "log.jsonl"), "a")
    ckpt = os.path.join(a.out, "last.pt")
    t_start = time.time() - state["wall_s"]
    t_ckpt = time.time()
    if a.qat:
        Q.ActQuant(a.qat_decay, a.qat_observer, a.qat_act_bits).install()
    # --qat: forward and backward on the int8-rounded weights (qat.WeightQuant); otherwise a no-op context
    wq = Q.WeightQuant(model) if a.qat else contextlib.nullcontext()
    model.train()
    pbar = tqdm(total=total_steps, initial=state["step"], dynamic_ncols=True, mininterval=5.0)
    run_loss = None
    while progress() < 1.0:
        ep = state["epoch"]
        rng_order = np.random.default_rng([a.seed, ep])
        order = rng_order.permutation(n_scenes)
        # augmentation is seeded per (seed, epoch, scene): a resumed run continues exactly at state["pos"]
        while state["pos"] < n_scenes and progress() < 1.0:
            idx = order[state["pos"] : state["pos"] + a.batch]
            samples, moved = [], []
            for i in idx:
                sc = ds.scene(int(i))
                if a.retarget > 0:  # its own stream: --retarget 0 leaves the augmentation draws unchanged
                    sc = D.retarget(sc, np.random.default_rng([a.seed, ep, int(i), 1]), a.retarget,
                                    a.retarget_min_move)
                if not a.no_augment:
                    sc = D.augment(sc, np.random.default_rng([a.seed, ep, int(i)]), noise=a.aug_noise, mirror=a.mirror)
                samples.append(D.make_sample(sc, cfg["crop"], partial=a.partial))
                if a.consistency > 0:
                    h = a.consistency_mm * 1e-3
                    noise = np.random.default_rng([a.seed, ep, int(i), 2]).uniform(-h, h, size=sc.xy.shape)
                    moved.append(D.make_sample(replace(sc, xy=sc.xy + noise), cfg["crop"], partial=a.partial))
            x, gt, mask, tgt = batch_tensors(samples, a.device)
            fm, fu = batch_masks(samples, a.device) if a.partial else (None, None)
            lr = a.lr * a.gamma ** sum(1 for m in miles if progress() >= m)
            for g in opt.param_groups:
                g["lr"] = lr * g["mult"]
            opt.zero_grad(set_to_none=True)
            with wq:
                out = model.run(x)
                loss, lreg, ldisp = loss_fn(out["traj"], out["disp"], gt, mask, tgt, a.target_weight, fm, fu,
                                            a.top1_weight, a.rank, out["score"], a.score_weight)
                if moved:
                    loss = loss + a.consistency * consistency_term(model, out, samples, moved, a.device)
                loss.backward()
            if a.clip > 0:
                torch.nn.utils.clip_grad_norm_(model.parameters(), a.clip)
            opt.step()
            state["step"] += 1
            state["pos"] += len(idx)
            lv = float(loss.detach())
            run_loss = lv if run_loss is None else 0.98 * run_loss + 0.02 * lv
            pbar.update(1)
            pbar.set_postfix(loss=f"{run_loss:.3f}", reg=f"{float(lreg):.3f}", disp=f"{float(ldisp):.3f}", lr=lr, refresh=False)
            if state["step"] % 50 == 0:
                log.write(
                    json.dumps(
                        {
                            "step": state["step"],
                            "epoch": state["step"] / steps_per_epoch,
                            "loss": lv,
                            "loss_avg": run_loss,
                            "reg": float(lreg),
                            "disp": float(ldisp),
                            "lr": lr,
                            "wall_s": time.time() - t_start,
                        }
                    )
                    + "\n"
                )
                log.flush()
            if time.time() - t_ckpt > 60 * a.checkpoint_minutes:
                state["wall_s"] = time.time() - t_start
                save_checkpoint(ckpt, model, opt, cfg, state, a)
                t_ckpt = time.time()
        if state["pos"] >= n_scenes:
            state["epoch"] += 1
            state["pos"] = 0
            rec = {"epoch": state["epoch"], "step": state["step"], "loss_avg": run_loss, "wall_s": time.time() - t_start}
            if val is not None:
                idx = np.arange(min(a.val_scenes, len(val)))
                with wq:  # --qat: the check runs the fake-quantized network (eval mode: frozen scales)
                    rec["val"] = quick_eval(model, val, idx, a.device, a.batch, cfg["crop"])
            state["history"].append(rec)
            print(json.dumps(rec), flush=True)
            log.write(json.dumps(rec) + "\n")
            log.flush()
            state["wall_s"] = time.time() - t_start
            save_checkpoint(os.path.join(a.out, f"epoch{state['epoch']}.pt"), model, opt, cfg, state, a)
    pbar.close()
    state["wall_s"] = time.time() - t_start
    state["final_loss_avg"] = run_loss
    save_checkpoint(ckpt, model, opt, cfg, state, a)
    print(json.dumps({"done": True, "step": state["step"], "wall_s": state["wall_s"], "loss_avg": run_loss}))


if __name__ == "__main__":
    main()
