"""Golden files for the Rust parity tests: ``tests/golden/<model>.safetensors`` from the committed weights.

For every model ``models/<model>.safetensors`` and every fixture scene (``tests/fixtures/synth_small.tpcnd``,
``tests/fixtures/av1_val.tpcnd``, ``tests/fixtures/av2_*.tpcnd``; at most ``--per-fixture`` scenes each) it stores
the preprocessed input, the output of every block and the ranked predictions (and, for the history head of issue 19,
each agent's frame, its history input and the mode probabilities). The layout is documented in
``tests/golden/README.md`` (written by this script). Deterministic: one CPU thread, f32, no randomness; running it
twice gives identical bytes.

    python tools/reference/golden.py
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import sys

import numpy as np
import torch

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import data as D  # noqa: E402
import export as E  # noqa: E402
import model as M  # noqa: E402
import sfile  # noqa: E402

ROOT = os.path.normpath(os.path.join(HERE, "..", ".."))
MODELS = ["synthetic", "av1-agents", "av1-history"]
MAX_FULL_ROWS = 512  # scenes with more points store block outputs for a subset of rows
SUBSET_ROWS = 256


def fixture_paths() -> list[str]:
    fx = ["tests/fixtures/synth_small.tpcnd", "tests/fixtures/av1_val.tpcnd"]
    fx += sorted(os.path.relpath(p, ROOT) for p in glob.glob(os.path.join(ROOT, "tests/fixtures/av2_*.tpcnd")))
    return fx


def rows_for(n: int) -> np.ndarray:
    """All rows for ``n <= 512``, else ``floor(m * n / 256)`` for m = 0..255 (strictly increasing since n > 256)."""
    if n <= MAX_FULL_ROWS:
        return np.arange(n, dtype=np.int32)
    return (np.arange(SUBSET_ROWS, dtype=np.int64) * n // SUBSET_ROWS).astype(np.int32)


@torch.no_grad()
def scene_tensors(model: M.TPCN, scene: D.Scene, n: int) -> dict:
    inp = M.preprocess(scene, model.cfg["crop"])
    x = M.collate([inp])
    out = model.run(x, return_blocks=True)
    traj, disp, blocks = out["traj"], out["disp"], out["blocks"]
    d, loc, world, order = M.postprocess(traj.numpy(), disp.numpy(), inp)  # ranked by disp, also with mode scores
    rows = rows_for(len(inp.positions))
    p = f"s{n}."
    t = {
        p + "positions": inp.positions.astype(np.float32),
        p + "features": inp.features.astype(np.float32),
        p + "instance": inp.instance.astype(np.int32),
        p + "key_frame": inp.key_frame.astype(np.int32),
        p + "rows": rows,
        p + "origin": inp.origin.astype(np.float64),
        p + "rotation": inp.rotation.astype(np.float64),
        p + "n_cropped": np.array([inp.n_cropped], dtype=np.int64),
        p + "agent_instance": inp.agent_instance.astype(np.int32),
        p + "anchor": inp.anchor.astype(np.float32),
        p + "disp": d.astype(np.float32),
        p + "traj_local": loc.astype(np.float32),
        p + "traj_world": world.astype(np.float64),
    }
    if M.head_option(model.cfg, "head_history"):
        t[p + "head_rot"] = inp.head_rot.astype(np.float32)
        t[p + "history"] = np.ascontiguousarray(inp.history.reshape(len(inp.agent_instance), -1)).astype(np.float32)
    if out["score"] is not None:
        sc = out["score"].numpy().astype(np.float32)
        e = np.exp(sc - sc.max(1, keepdims=True))
        t[p + "prob"] = np.take_along_axis(e / e.sum(1, keepdims=True), order, 1).astype(np.float32)
    for b, (s, f) in enumerate(blocks):
        t[p + f"block{b}.spatial"] = np.ascontiguousarray(s.numpy()[rows]).astype(np.float32)
        t[p + f"block{b}.temporal"] = np.ascontiguousarray(f.numpy()[rows]).astype(np.float32)
    return t


def write_golden(name: str, fixtures: list[str], per_fixture: int, out_dir: str) -> str:
    weights = f"models/{name}.safetensors"
    model = M.load_weights(os.path.join(ROOT, weights))
    tensors, scenes = {}, []
    for fx in fixtures:
        path = os.path.join(ROOT, fx)
        if not os.path.exists(path):
            print(f"  {fx}: missing, skipped")
            continue
        ds = D.Dataset(path)
        for i in range(min(per_fixture, len(ds))):
            n = len(scenes)
            tensors.update(scene_tensors(model, ds.scene(i), n))
            scenes.append({"fixture": fx, "index": i})
            print(f"  s{n}: {fx} scene {i}: {len(tensors[f's{n}.positions'])} points, "
                  f"{len(tensors[f's{n}.agent_instance'])} agents, {len(tensors[f's{n}.rows'])} rows")
    meta = {
        "format": "tpcn-golden",
        "version": "1",
        "weights": weights,
        "scenes": json.dumps(scenes),
        "config": E.config_json(model.cfg),
    }
    out = os.path.join(out_dir, f"{name}.safetensors")
    sfile.write(out, tensors, meta)
    return out


README = """# Golden files for the Rust parity tests

Written by `tools/reference/golden.py` from the committed weights `models/<model>.safetensors` and the committed
fixtures; the PyTorch reference (`tools/reference/model.py`) computes every value. Regenerate everything (all
files, deterministic, identical bytes on a rerun with the same torch build and CPU; another CPU or build can move the
last bits of some values, within the tolerances below; needs the reference venv, see
`tools/reference/requirements.txt`):

```sh
python tools/reference/golden.py
```

## Files

| file | weights | |
|---|---|---|
| `synthetic.safetensors` | `models/synthetic.safetensors` | trained on synthetic scenes (agents + map) |
| `av1-agents.safetensors` | `models/av1-agents.safetensors` | trained on 2,500 AV1 sequences (agents only) |
| `av1-history.safetensors` | `models/av1-history.safetensors` | issue 19's history head (config version 2, `head_history` 1, `mode_scores` 1, `head` 512) on the frozen blocks of `av1-agents` |

All files hold the same scenes: the first {per_fixture} scenes (fewer if the file has fewer) of each of
{fixtures}, in this order, numbered n = 0, 1, ... (missing fixture files are skipped; the metadata lists what is
there).

## Layout (safetensors)

Metadata:

- `format` = `tpcn-golden`, `version` = `1`
- `weights`: repo path of the weights the values come from (`models/<model>.safetensors`)
- `scenes`: JSON list, entry n = `{{"fixture": <repo path of a .tpcnd>, "index": <scene index in it>}}`
- `config`: the weights' `tpcn.config` (copy, for convenience; version 2 with `head_history` and `mode_scores` for
  `av1-history`)

Tensors of scene n (all little-endian, shapes as stated; `N` points after the crop, `A` forecast agents,
`K` modes, `T` = 30, `C` block width, `M` stored rows):

| name | dtype | shape | meaning (docs/MODEL.md section) |
|---|---|---|---|
| `s{{n}}.positions` | F32 | [N, 2] | local positions P after the crop, canonical order (2.3, 2.5) |
| `s{{n}}.features` | F32 | [N, 8] | input features F_0 (2.7) |
| `s{{n}}.instance` | I32 | [N] | instance index `ins` (2.6) |
| `s{{n}}.key_frame` | I32 | [N] | key frame `kt` (2.6) |
| `s{{n}}.rows` | I32 | [M] | point indices whose block outputs are stored: all points (`0..N`) when N <= {full}, else the {sub} rows `floor(m * N / {sub})`, m = 0..{sub_1} |
| `s{{n}}.block{{b}}.spatial` | F32 | [M, C] | S_b, the fusion output of block b (3.2), rows `s{{n}}.rows`, b = 0..3 |
| `s{{n}}.block{{b}}.temporal` | F32 | [M, C] | F_(b+1), the temporal module output of block b (3.3), rows `s{{n}}.rows` |
| `s{{n}}.origin` | F64 | [2] | origin o (2.1) |
| `s{{n}}.rotation` | F64 | [2] | (c, s) (2.3) |
| `s{{n}}.n_cropped` | I64 | [1] | observed points removed by the crop (2.5) |
| `s{{n}}.agent_instance` | I32 | [A] | instance index of each forecast agent, target first, then canonical order (3.4) |
| `s{{n}}.anchor` | F32 | [A, 2] | each agent's anchor (its last surviving point), local (3.4) |
| `s{{n}}.disp` | F32 | [A, K] | disp sorted ascending (stable) (3.4) |
| `s{{n}}.traj_local` | F32 | [A, K, T, 2] | anchor + traj, modes in the order of `disp`, local frame |
| `s{{n}}.traj_world` | F64 | [A, K, T, 2] | the same in world coordinates, f64 (3.4 "Back to world") |

Models with `head_history` 1 (`av1-history`) also store, per scene (`H` = `history` = 20):

| name | dtype | shape | meaning |
|---|---|---|---|
| `s{{n}}.head_rot` | F32 | [A, 2] | each forecast agent's own frame (c, s), from its surviving points (`model.agent_frames`) |
| `s{{n}}.history` | F32 | [A, 3H] | the head's history input, slot-major: entries `3f .. 3f+2` are frame f's (x, y) offset from the anchor in the agent's frame / 10 and the valid flag 1; (0, 0, 0) where the agent has no surviving point at frame f |

With `head_history` the head's trajectory is in the agent's frame; `traj_local` is it rotated to the local frame,
`(c*tx - s*ty, s*tx + c*ty)` with `head_rot`, plus the anchor.

Models with `mode_scores` 1 (`av1-history`) also store:

| name | dtype | shape | meaning |
|---|---|---|---|
| `s{{n}}.prob` | F32 | [A, K] | softmax over the K modes of `head.score`'s logits (`exp(z - max z) / sum`), in the order of `disp` (entry k belongs to `traj_local[:, k]`) |

The modes of every file, `av1-history` included, are ranked by `disp` ascending (stable), not by the scores.

Tolerances (MODEL.md): f32 values within 1e-4 relative or 1e-3 m; integer tensors and the sorted mode order exactly
(where two `disp` values are closer than the tolerance the order may legitimately differ).
"""


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--models", default=",".join(MODELS), help="comma list of model names under models/")
    p.add_argument("--per-fixture", type=int, default=2)
    p.add_argument("--out-dir", default=os.path.join(ROOT, "tests", "golden"))
    a = p.parse_args(argv)
    torch.set_num_threads(1)
    torch.use_deterministic_algorithms(True)
    os.makedirs(a.out_dir, exist_ok=True)
    fixtures = fixture_paths()
    for name in [m for m in a.models.split(",") if m]:
        print(f"{name}:")
        out = write_golden(name, fixtures, a.per_fixture, a.out_dir)
        print(f"  wrote {os.path.relpath(out, ROOT)} ({os.path.getsize(out)} bytes)")
    fx_list = ", ".join(f"`{f}`" for f in fixtures[:2]) + " and every `tests/fixtures/av2_*.tpcnd` (sorted by name)"
    with open(os.path.join(a.out_dir, "README.md"), "w") as f:
        f.write(README.format(per_fixture=a.per_fixture, fixtures=fx_list, full=MAX_FULL_ROWS, sub=SUBSET_ROWS,
                              sub_1=SUBSET_ROWS - 1))


if __name__ == "__main__":
    main()
