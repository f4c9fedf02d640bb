"""Checkpoint (train.py ``.pt``) -> safetensors with exactly the MODEL.md section 6 tensor names, f32.

Metadata: ``tpcn.config`` = JSON of the MODEL.md section 5 keys (in that order), ``tpcn.source`` = free text (the
checkpoint's training step and file name).

    python tools/reference/export.py /work/runs/synth/last.pt models/synthetic.safetensors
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


def config_json(cfg: dict) -> str:
    """Compact JSON of the section 5 keys in table order, then the head options that are on (model.HEAD_OPTIONS:
    issue 19's head, which `tpcn-tools convert` does not accept yet)."""
    keys = M.CONFIG_KEYS + [k for k in M.HEAD_OPTIONS if M.head_option(cfg, k)]
    return json.dumps({k: cfg[k] for k in keys}, separators=(",", ":"))


def export(model: M.TPCN, path: str, source: str = "") -> None:
    """Write ``model`` to ``path``; raises ValueError if a tensor name or shape is off the MODEL.md table."""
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


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("checkpoint")
    p.add_argument("out")
    a = p.parse_args(argv)
    ck = torch.load(a.checkpoint, map_location="cpu", weights_only=False)
    if ck.get("ablate"):
        raise SystemExit(f"{a.checkpoint}: an ablation run ({','.join(ck['ablate'])}) is not the MODEL.md network; "
                         "evaluate it with evaluate.py on the checkpoint instead")
    model = M.TPCN(ck["config"])
    model.load_state_dict(ck["model"], strict=True)
    st = ck.get("state", {})
    src = f"tools/reference/train.py checkpoint {os.path.basename(a.checkpoint)}, step {st.get('step')}"
    export(model, a.out, src)
    print(f"wrote {a.out}: {sum(v.numel() for v in model.state_dict().values())} parameters, config {config_json(model.cfg)}")


if __name__ == "__main__":
    main()
