"""Checkpoint (train.py or train_head.py ``.pt``) -> safetensors with exactly the MODEL.md section 6 tensor names, f32.

Metadata: ``tpcn.config`` = JSON of the MODEL.md section 5 keys (in that order; :func:`config_json`),
``tpcn.source`` = free text (the training script, the checkpoint's file name and its step or epoch).
A config with ``head_frames`` (a reference-only experiment) is refused.

    python tools/reference/export.py $RUNS/synth/last.pt models/synthetic.safetensors
    python tools/reference/export.py $RUNS/head10/last.pt models/av1-history.safetensors
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import model as M  # noqa: E402
import sfile  # noqa: E402


def expected_shapes(cfg: dict) -> dict:
    """The MODEL.md section 6 table: tensor name -> shape (with issue 19's head options where the config has them)."""
    c, cb, cm, h, k, t = cfg["width"], cfg["bottleneck"], cfg["temporal"], cfg["head"], cfg["modes"], cfg["horizon"]
    out = {}
    for b in range(4):
        cin = 8 if b == 0 else c
        p = f"blocks.{b}."
        out[p + "point.weight"], out[p + "point.bias"] = [c, 2 + cin], [c]
        out[p + "voxel.proj.weight"], out[p + "voxel.proj.bias"] = [c, cin], [c]
        out[p + "voxel.down.weight"], out[p + "voxel.down.bias"] = [cb, c], [cb]
        out[p + "voxel.conv.weight"], out[p + "voxel.conv.bias"] = [9, cb, cb], [cb]
        out[p + "voxel.up.weight"], out[p + "voxel.up.bias"] = [c, cb], [c]
        out[p + "voxel.to_point.weight"], out[p + "voxel.to_point.bias"] = [c, c + 2], [c]
        out[p + "fuse.weight"], out[p + "fuse.bias"] = [c, 2 * c], [c]
        for j in range(len(cfg["intervals"])):
            out[p + f"temporal.mil.{j}.weight"] = [cm, c if j == 0 else 2 * cm]
            out[p + f"temporal.mil.{j}.bias"] = [cm]
        out[p + "temporal.out.weight"], out[p + "temporal.out.bias"] = [c, 4 * cm], [c]
    hist, frames = M.head_option(cfg, "head_history"), M.head_option(cfg, "head_frames")
    fc1_in = c + (3 * cfg["history"] if hist else 0) + frames * cfg["history"]
    if frames:
        out["head.frame.weight"], out["head.frame.bias"] = [frames, c], [frames]
    out["head.fc1.weight"], out["head.fc1.bias"] = [h, fc1_in], [h]
    out["head.fc2.weight"], out["head.fc2.bias"] = [h, h], [h]
    out["head.traj.weight"], out["head.traj.bias"] = [k * t * 2, h], [k * t * 2]
    out["head.disp.weight"], out["head.disp.bias"] = [k, h], [k]
    if M.head_option(cfg, "mode_scores"):
        out["head.score.weight"], out["head.score.bias"] = [k, h], [k]
    return out


HEAD_FRAMES_REFUSED = "head_frames is a reference-only experiment; the core does not run it"


def check_exportable(cfg: dict) -> None:
    """Raise ValueError if ``cfg`` is not a MODEL.md config the core runs (``head_frames`` > 0)."""
    M.check_config(cfg)
    if M.head_option(cfg, "head_frames"):
        raise ValueError(f"{HEAD_FRAMES_REFUSED} (config head_frames {cfg['head_frames']})")
    if cfg.get("soft_voxels", 0):
        raise ValueError("soft_voxels is a reference-only experiment; the core does not run it (config soft_voxels 1)")


def config_json(cfg: dict) -> str:
    """Compact JSON of the MODEL.md section 5 keys in table order. ``version`` 2 with ``head_history`` and
    ``mode_scores`` after ``crop`` where either is on; with both off exactly the version-1 JSON (no head keys), so a
    pooled-head model exports byte-identically whatever its in-memory version. Refuses ``head_frames``."""
    check_exportable(cfg)
    v2 = any(M.head_option(cfg, k) for k in M.V2_KEYS)
    out = {k: cfg[k] for k in M.CONFIG_KEYS}
    out["version"] = 2 if v2 else 1
    if v2:
        for k in M.V2_KEYS:
            out[k] = M.head_option(cfg, k)
    return json.dumps(out, separators=(",", ":"))


def export(model: M.TPCN, path: str, source: str = "") -> None:
    """Write ``model`` to ``path``; raises ValueError if a tensor name or shape is off the MODEL.md table or the
    config is not exportable (:func:`check_exportable`)."""
    check_exportable(model.cfg)
    sd = model.state_dict()
    want = expected_shapes(model.cfg)
    if set(sd) != set(want):
        raise ValueError(f"state_dict names differ from MODEL.md: missing {set(want) - set(sd)}, extra {set(sd) - set(want)}")
    tensors = {}
    for name, shape in want.items():
        if list(sd[name].shape) != shape:
            raise ValueError(f"tensor {name}: shape {list(sd[name].shape)}, MODEL.md says {shape}")
        tensors[name] = sd[name].detach().to("cpu", torch.float32).contiguous().numpy()
    meta = {"tpcn.config": config_json(model.cfg)}
    if source:
        meta["tpcn.source"] = source
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    sfile.write(path, tensors, meta)


def source_note(ck: dict, checkpoint: str) -> str:
    """``tpcn.source``: the training script, the checkpoint's file name and its step (train.py) or, for a
    train_head.py checkpoint (its ``args`` name a ``body``), the body, the head arguments and the epochs."""
    name = os.path.basename(checkpoint)
    st, args = ck.get("state", {}), ck.get("args") or {}
    if "body" in args:  # train_head.py: a new head on a frozen body; file names only, never machine paths
        keys = ("head", "epochs", "top1_weight", "target_weight", "score_weight", "frames", "noisy_copies",
                "weight_decay", "swa_from", "body_rows", "seed")
        opts = " ".join(f"--{k.replace('_', '-')} {args[k]}" for k in keys if k in args)
        if args.get("mirror"):
            opts += " --mirror"
        body = str(args["body"])
        body = os.path.basename(body) if os.path.isabs(body) else body
        data = os.path.basename(str(args.get("data", "")))
        return (f"tools/reference/train_head.py checkpoint {name} (body {body}, data {data}, {opts}), "
                f"epoch {st.get('epoch')}")
    return f"tools/reference/train.py checkpoint {name}, step {st.get('step')}"


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("checkpoint")
    p.add_argument("out")
    a = p.parse_args(argv)
    ck = torch.load(a.checkpoint, map_location="cpu", weights_only=False)
    if ck.get("ablate"):
        raise SystemExit(f"{a.checkpoint}: an ablation run ({','.join(ck['ablate'])}) is not the MODEL.md network; "
                         "evaluate it with evaluate.py on the checkpoint instead")
    cfg = M.upgrade_config(ck["config"])
    try:
        check_exportable(cfg)
    except ValueError as e:
        raise SystemExit(f"{a.checkpoint}: {e}")
    model = M.TPCN(cfg)
    model.load_state_dict(ck["model"], strict=True)
    export(model, a.out, source_note(ck, a.checkpoint))
    print(f"wrote {a.out}: {sum(v.numel() for v in model.state_dict().values())} parameters, config {config_json(model.cfg)}")


if __name__ == "__main__":
    main()
