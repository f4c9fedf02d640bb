"""TPCN reference model, exactly as docs/MODEL.md specifies it.

Two parts:

* :func:`preprocess` (numpy): one scene in world coordinates -> the network input of MODEL.md section 2
  (origin, heading rule, f64 rotation then f32, raw features on the uncropped instances, crop, instance indices,
  key frames, the 8 input features, anchors of the forecast agents).
* :class:`TPCN` (torch): the network of MODEL.md section 3 on a *batch* of preprocessed scenes whose points are
  concatenated (:func:`collate`). Every key that groups points (ball-query cells, voxels, instance-time keys,
  instances) carries the scene index, so scenes never mix. Plain PyTorch ops only; runs on CPU and CUDA.

:func:`postprocess` ranks modes by ``disp`` (stable), adds the anchors and goes back to world coordinates in f64.

Parameter names (``state_dict()`` keys) are exactly the tensor names of MODEL.md section 6.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field

import numpy as np
import torch
from torch import nn

KIND_TARGET = 0
KIND_AGENT = 1
KIND_LANE = 2
NOW = 19  # the "now" frame

DEFAULT_CONFIG = {
    "version": 1,
    "in_features": 8,
    "width": 64,
    "bottleneck": 32,
    "temporal": 32,
    "head": 128,
    "radii": [0.2, 0.4, 0.8, 1.6],
    "voxel_sizes": [0.2, 0.2, 0.2, 0.2],
    "nsample": 16,
    "intervals": [2, 4, 6, 8, 16],
    "modes": 6,
    "horizon": 30,
    "history": 20,
    "crop": 48.0,
}
CONFIG_KEYS = list(DEFAULT_CONFIG)

# Head options beyond the plain pooled head (issue 19's history head). ``head_history`` and ``mode_scores`` are part of
# MODEL.md's config schema version 2 (both keys present, 0 or 1 each; version 1 has neither and means both 0);
# ``head_frames`` is a reference-only experiment (the Rust core does not run it, export refuses it). A config without
# them, or with them at 0, is exactly the pooled-head network.
# ``head_history`` 1: each forecast agent's head also reads its own ordered history (one slot per observed frame:
# position relative to its anchor in the agent's own heading frame, / HIST_SCALE, and a valid flag) and predicts its
# trajectory in that frame (see :func:`agent_frames`). ``mode_scores`` 1: a ``head.score`` layer gives one logit per
# mode (softmax: the mode probabilities), trained by cross-entropy towards the best mode. MODEL.md ranks by ``disp``
# either way; :func:`postprocess` ranks by the scores only when given them (``evaluate.py --rank score``).
# ``head_frames`` Cf > 0: the head also reads the agent's block-4 features frame by frame: ``ReLU(head.frame(F_4[i]))``
# (width Cf) of the agent's point at each observed frame, in one slot per frame (zeros where it has none).
HEAD_OPTIONS = {"head_history": 0, "mode_scores": 0, "head_frames": 0}
# ``soft_voxels`` 1 (reference-only experiment, issue 19's stability; the core does not run it, export refuses it):
# every point is splatted onto the four voxels whose centres surround it with bilinear weights (a weighted
# scatter-mean, divided by max(weight sum, 1)), a voxel's bottleneck input is faded by its occupancy min(weight
# sum, 1), voxel -> point reads the bilinear interpolation of the four voxels' outputs, and the in-voxel embedding
# is the triangle wave 1 - 2 |2 u - 1| of the in-voxel position u (continuous where 2 u - 1 jumps from +1 to -1): the
# voxel branch is a continuous function of the positions (:func:`voxelize_soft`). Same weights and shapes.
REF_OPTIONS = {"soft_voxels": 0}
V2_KEYS = ("head_history", "mode_scores")  # the config version 2 keys, in MODEL.md section 5 order (after ``crop``)
HIST_SCALE = 10.0


def make_config(**overrides) -> dict:
    """A full MODEL.md section 5 config: the defaults with ``overrides`` applied (unknown keys are an error).

    ``version`` follows from the head options unless given: 2 (with both :data:`V2_KEYS`, after ``crop``) where
    ``head_history`` or ``mode_scores`` is on, else 1 (without them). ``head_frames`` is added only where it is on."""
    cfg = json.loads(json.dumps(DEFAULT_CONFIG))
    heads = {}
    for k, v in overrides.items():
        if k in HEAD_OPTIONS:
            heads[k] = int(v)
            continue
        if k in REF_OPTIONS:
            if int(v):
                heads[k] = int(v)
            continue
        if k not in cfg:
            raise KeyError(f"unknown config key {k!r}")
        cfg[k] = v
    if "version" not in overrides:
        cfg["version"] = 2 if any(heads.get(k, 0) for k in V2_KEYS) else 1
    for k in V2_KEYS:
        if cfg["version"] == 2 or heads.get(k, 0):  # on in a version-1 config: left for check_config to refuse
            cfg[k] = heads.get(k, 0)
    for k in ("head_frames", *REF_OPTIONS):
        if heads.get(k, 0):
            cfg[k] = heads[k]
    check_config(cfg)
    return cfg


def upgrade_config(cfg: dict) -> dict:
    """A copy of ``cfg`` in the current schema: checkpoints written before config version 2 carry the head options
    in a version-1 config (only the keys that were on); those become version 2 with both :data:`V2_KEYS`. Any other
    config is returned unchanged (copied). For ``.pt`` checkpoints only; exported files must already conform."""
    cfg = json.loads(json.dumps(cfg))
    if cfg.get("version") == 1 and any(k in cfg for k in V2_KEYS):
        out = {k: cfg[k] for k in CONFIG_KEYS if k in cfg}
        out["version"] = 2
        for k in V2_KEYS:
            out[k] = cfg.get(k, 0)
        out.update({k: v for k, v in cfg.items() if k not in out})
        cfg = out
    return cfg


def check_config(cfg: dict) -> None:
    """Raise ValueError naming the key if ``cfg`` is not a usable MODEL.md config (version 1: no head keys; version
    2: both ``head_history`` and ``mode_scores``, 0 or 1; ``head_frames``, reference only, may be in either)."""
    missing = [k for k in CONFIG_KEYS if k not in cfg]
    if missing:
        raise ValueError(f"config lacks keys {missing}")
    extra = [k for k in cfg if k not in CONFIG_KEYS and k not in HEAD_OPTIONS and k not in REF_OPTIONS]
    if extra:
        raise ValueError(f"config has unknown keys {extra}")
    if cfg["version"] == 1:
        present = [k for k in V2_KEYS if k in cfg]
        if present:
            raise ValueError(f"config version 1 cannot have {present} (config version 2 keys)")
    elif cfg["version"] == 2:
        absent = [k for k in V2_KEYS if k not in cfg]
        if absent:
            raise ValueError(f"config version 2 lacks keys {absent}")
    else:
        raise ValueError(f"config version {cfg['version']} is not 1 or 2")
    if cfg["in_features"] != 8:
        raise ValueError("config in_features must be 8")
    if len(cfg["radii"]) != 4 or len(cfg["voxel_sizes"]) != 4:
        raise ValueError("config radii and voxel_sizes need 4 entries each")
    for k in ("width", "bottleneck", "temporal", "head", "nsample", "modes", "horizon"):
        if not isinstance(cfg[k], int) or cfg[k] <= 0:
            raise ValueError(f"config {k} must be a positive integer")
    if not cfg["intervals"] or any((not isinstance(t, int)) or t <= 0 for t in cfg["intervals"]):
        raise ValueError("config intervals must be positive integers")
    if any(r <= 0 for r in cfg["radii"]) or any(s <= 0 for s in cfg["voxel_sizes"]) or cfg["crop"] <= 0:
        raise ValueError("config radii, voxel_sizes and crop must be positive")
    for k in V2_KEYS:
        v = cfg.get(k, 0)
        if not isinstance(v, int) or v not in (0, 1):
            raise ValueError(f"config {k} must be 0 or 1")
    if not isinstance(cfg.get("head_frames", 0), int) or cfg.get("head_frames", 0) < 0:
        raise ValueError("config head_frames must be a non-negative integer")
    if cfg.get("soft_voxels", 0) not in (0, 1):
        raise ValueError("config soft_voxels must be 0 or 1")


def head_option(cfg: dict, key: str) -> int:
    """The value of a :data:`HEAD_OPTIONS` key (0 where the config leaves it out)."""
    return int(cfg.get(key, HEAD_OPTIONS[key]))


# ----------------------------------------------------------------------------------------------------------------
# Preprocessing (MODEL.md section 2), numpy, one scene
# ----------------------------------------------------------------------------------------------------------------


@dataclass
class SceneInput:
    """One preprocessed scene (MODEL.md section 2); point arrays are in canonical order after cropping."""

    origin: np.ndarray  # [2] f64, world position of the target at t = 19
    rotation: np.ndarray  # [2] f64, (c, s)
    positions: np.ndarray  # [N, 2] f32, local
    features: np.ndarray  # [N, 8] f32
    instance: np.ndarray  # [N] i32, instance index among the surviving instances
    key_frame: np.ndarray  # [N] i32
    instance_kind: np.ndarray  # [I] u8, kind of each surviving instance
    instance_source: np.ndarray  # [I] i64, index of each surviving instance in the scene's instance list
    n_cropped: int  # number of observed points removed by the crop
    agent_instance: np.ndarray  # [A] i32, surviving instance index of each forecast agent (target first)
    anchor: np.ndarray  # [A, 2] f32, local position of each forecast agent's last surviving point
    head_rot: np.ndarray = None  # [A, 2] f32, (c, s) of each forecast agent's own heading in the local frame
    history: np.ndarray = None  # [A, H, 3] f32, per observed frame: agent-frame offset from the anchor / 10, valid
    extra: dict = field(default_factory=dict)


def rotation_of(target_xy: np.ndarray, target_frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Origin and (c, s) of MODEL.md section 2 steps 1-3 from the target's observed points (f64)."""
    now = np.nonzero(target_frames == NOW)[0]
    if len(now) != 1:
        raise ValueError("the target is not observed exactly once at t = 19")
    k_now = int(now[0])
    o = target_xy[k_now].astype(np.float64)
    h = None
    # earlier points, from t = 18 backwards (frames strictly increase within an instance)
    earlier = [k for k in range(len(target_frames)) if target_frames[k] < NOW]
    earlier.sort(key=lambda k: -int(target_frames[k]))
    for k in earlier:
        d = o - target_xy[k]
        if math.sqrt(d[0] * d[0] + d[1] * d[1]) >= 0.5:
            h = d
            break
    if h is None:
        c, s = 1.0, 0.0
    else:
        n = math.sqrt(h[0] * h[0] + h[1] * h[1])
        c, s = float(h[0]) / n, float(h[1]) / n
    return o, np.array([c, s], dtype=np.float64)


def to_local(xy: np.ndarray, origin: np.ndarray, rot: np.ndarray) -> np.ndarray:
    """World [n, 2] f64 -> local [n, 2] f32: ``d = p - o; lx = c*dx + s*dy; ly = -s*dx + c*dy`` in f64."""
    c, s = float(rot[0]), float(rot[1])
    d = np.asarray(xy, dtype=np.float64) - origin[None, :]
    lx = c * d[:, 0] + s * d[:, 1]
    ly = -s * d[:, 0] + c * d[:, 1]
    return np.stack([lx, ly], axis=1).astype(np.float32)


def to_world(local: np.ndarray, origin: np.ndarray, rot: np.ndarray) -> np.ndarray:
    """Local f32 [..., 2] -> world f64: ``w = o + (c*lx - s*ly, s*lx + c*ly)``."""
    c, s = float(rot[0]), float(rot[1])
    lx = np.asarray(local[..., 0], dtype=np.float64)
    ly = np.asarray(local[..., 1], dtype=np.float64)
    wx = origin[0] + (c * lx - s * ly)
    wy = origin[1] + (s * lx + c * ly)
    return np.stack([wx, wy], axis=-1)


def raw_features(kind: int, loc: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """Per-point (dx, dy) of MODEL.md 2.4 for one uncropped instance, f32 from the local f32 coordinates."""
    n = len(loc)
    out = np.zeros((n, 2), dtype=np.float32)
    if n < 2:
        return out
    if kind != KIND_LANE:
        dp = loc[1:] - loc[:-1]
        dt = (frames[1:] - frames[:-1]).astype(np.float32)
        out[1:] = dp / dt[:, None]
    else:
        seg = loc[1:] - loc[:-1]  # seg[k] = p_{k+1} - p_k
        seg = np.concatenate([seg, seg[-1:]], axis=0)  # last point: segment from the previous point
        norm = np.sqrt(seg[:, 0] * seg[:, 0] + seg[:, 1] * seg[:, 1]).astype(np.float32)
        ok = norm > 0
        out[ok] = seg[ok] / norm[ok, None]
    return out


def agent_frames(points: list[np.ndarray], frames: list[np.ndarray], history: int = 20):
    """Each forecast agent's own frame and ordered history (``head_history``), from its surviving local points.

    Origin: the anchor (last surviving point). Heading: MODEL.md section 2's rule on the agent's own points, in f32:
    the first earlier point ``q`` (scanning backwards) with ``|anchor - q| >= 0.5`` m gives ``h = anchor - q``,
    ``(c, s) = h / |h|``; none: ``(1, 0)``. History slot ``f`` (the observed frame): ``(c*dx + s*dy, -s*dx + c*dy) /
    HIST_SCALE`` with ``d = p_f - anchor``, and 1; a frame the agent lacks is ``(0, 0, 0)``. Returns
    (rot [A, 2] f32, hist [A, history, 3] f32)."""
    a = len(points)
    rot = np.zeros((a, 2), dtype=np.float32)
    hist = np.zeros((a, history, 3), dtype=np.float32)
    half = np.float32(0.5)
    for k in range(a):
        p, fr = points[k].astype(np.float32), frames[k]
        anc = p[-1]
        c, s = np.float32(1.0), np.float32(0.0)
        for q in p[-2::-1]:
            h = anc - q
            n = np.sqrt(h[0] * h[0] + h[1] * h[1], dtype=np.float32)
            if n >= half:
                c, s = h[0] / n, h[1] / n
                break
        rot[k] = (c, s)
        d = p - anc[None, :]
        lx = (c * d[:, 0] + s * d[:, 1]) / np.float32(HIST_SCALE)
        ly = (-s * d[:, 0] + c * d[:, 1]) / np.float32(HIST_SCALE)
        ok = (fr >= 0) & (fr < history)
        hist[k, fr[ok], 0] = lx[ok]
        hist[k, fr[ok], 1] = ly[ok]
        hist[k, fr[ok], 2] = 1.0
    return rot, hist


def preprocess(scene, crop: float = 48.0) -> SceneInput:
    """MODEL.md section 2 for one scene.

    ``scene`` has ``kind`` [I] (0/1/2), ``point_offsets`` [I+1] (local to the scene), ``xy`` [P, 2] f64 world and
    ``frame`` [P] i32 (see data.Scene).
    """
    kinds = np.asarray(scene.kind).astype(np.int64)
    po = np.asarray(scene.point_offsets).astype(np.int64)
    xy = np.asarray(scene.xy, dtype=np.float64)
    fr = np.asarray(scene.frame).astype(np.int32)
    targets = np.nonzero(kinds == KIND_TARGET)[0]
    if len(targets) != 1:
        raise ValueError(f"scene has {len(targets)} targets, expected exactly one")
    ti = int(targets[0])
    origin, rot = rotation_of(xy[po[ti] : po[ti + 1]], fr[po[ti] : po[ti + 1]])
    loc = to_local(xy, origin, rot)
    crop32 = np.float32(crop)
    keep = (np.abs(loc[:, 0]) <= crop32) & (np.abs(loc[:, 1]) <= crop32)

    pos_l, feat_l, ins_l, kt_l = [], [], [], []
    inst_kind, inst_src = [], []
    agents, anchors = [], []
    agent_pts, agent_frs = {}, {}
    target_ins = -1
    for i in range(len(kinds)):
        a, b = int(po[i]), int(po[i + 1])
        if b <= a:
            continue
        k = int(kinds[i])
        raw = raw_features(k, loc[a:b], fr[a:b])
        m = keep[a:b]
        if not m.any():
            continue
        ins = len(inst_kind)
        inst_kind.append(k)
        inst_src.append(i)
        p = loc[a:b][m]
        n = len(p)
        f = np.zeros((n, 8), dtype=np.float32)
        f[:, 0] = p[:, 0] / crop32
        f[:, 1] = p[:, 1] / crop32
        f[:, 2:4] = raw[m]
        if k == KIND_LANE:
            kt = np.zeros(n, dtype=np.int32)
        else:
            kt = fr[a:b][m].astype(np.int32)
            f[:, 4] = (kt.astype(np.float32) - np.float32(NOW)) / np.float32(NOW)
        f[:, 5 + k] = 1.0
        pos_l.append(p)
        feat_l.append(f)
        ins_l.append(np.full(n, ins, dtype=np.int32))
        kt_l.append(kt)
        if k == KIND_TARGET:
            target_ins = ins
            target_anchor = p[-1]
        elif k == KIND_AGENT:
            agents.append(ins)
            anchors.append(p[-1])
        if k != KIND_LANE:
            agent_pts[ins], agent_frs[ins] = p, kt
    if target_ins < 0:
        raise ValueError("the target lost every point in the crop")  # cannot happen: its t=19 point is (0, 0)
    agent_instance = np.array([target_ins] + agents, dtype=np.int32)
    anchor = np.array([target_anchor] + anchors, dtype=np.float32).reshape(-1, 2)
    head_rot, history = agent_frames([agent_pts[int(i)] for i in agent_instance],
                                     [agent_frs[int(i)] for i in agent_instance])
    return SceneInput(
        origin=origin,
        rotation=rot,
        positions=np.concatenate(pos_l).astype(np.float32),
        features=np.concatenate(feat_l).astype(np.float32),
        instance=np.concatenate(ins_l),
        key_frame=np.concatenate(kt_l),
        instance_kind=np.array(inst_kind, dtype=np.uint8),
        instance_source=np.array(inst_src, dtype=np.int64),
        n_cropped=int((~keep).sum()),
        agent_instance=agent_instance,
        anchor=anchor,
        head_rot=head_rot,
        history=history,
    )


def collate(inputs: list[SceneInput], device="cpu") -> dict:
    """Concatenate scenes into one batch: instance ids are offset per scene, ``batch`` gives each point's scene."""
    pos, feat, ins, kt, bat, ag, anc, agb, hrot, hist = [], [], [], [], [], [], [], [], [], []
    off = 0
    for s, x in enumerate(inputs):
        n = len(x.positions)
        pos.append(x.positions)
        feat.append(x.features)
        ins.append(x.instance.astype(np.int64) + off)
        kt.append(x.key_frame.astype(np.int64))
        bat.append(np.full(n, s, dtype=np.int64))
        ag.append(x.agent_instance.astype(np.int64) + off)
        anc.append(x.anchor)
        agb.append(np.full(len(x.agent_instance), s, dtype=np.int64))
        hrot.append(x.head_rot)
        hist.append(x.history.reshape(len(x.agent_instance), -1))
        off += len(x.instance_kind)

    def t(a, dt):
        return torch.from_numpy(np.ascontiguousarray(np.concatenate(a))).to(device=device, dtype=dt)

    return {
        "positions": t(pos, torch.float32),
        "features": t(feat, torch.float32),
        "instance": t(ins, torch.int64),
        "key_frame": t(kt, torch.int64),
        "batch": t(bat, torch.int64),
        "n_instances": off,
        "agent_instance": t(ag, torch.int64),
        "agent_batch": t(agb, torch.int64),
        "anchor": t(anc, torch.float32),
        "head_rot": t(hrot, torch.float32),
        "history": t(hist, torch.float32),
    }


# ----------------------------------------------------------------------------------------------------------------
# Grouping helpers
# ----------------------------------------------------------------------------------------------------------------

# Integer keys pack (scene, cell x, cell y) as ((scene * R) + (cx + OFF)) * R + (cy + OFF); cells stay far below OFF.
_R = 1 << 21
_OFF = 1 << 20


def _div(a: torch.Tensor, s: float) -> torch.Tensor:
    """IEEE f32 division by the f32 value of ``s`` (a tensor divisor, never a reciprocal multiplication)."""
    return a / torch.full((1,), float(np.float32(s)), dtype=a.dtype, device=a.device)


def _cell_key(batch: torch.Tensor, cx: torch.Tensor, cy: torch.Tensor) -> torch.Tensor:
    return (batch * _R + (cx + _OFF)) * _R + (cy + _OFF)


def ball_query(P: torch.Tensor, batch: torch.Tensor, r: float, ns: int) -> torch.Tensor:
    """MODEL.md 3.1 ball query: ``[N, ns]`` neighbour indices (-1 = none), nearest first.

    Candidates of i: every j of the same scene with ``d2 = ex*ex + ey*ey <= r*r`` (f32). Kept: the first ``ns`` by
    the key ``(d2, P[j].x, P[j].y, j)``. Candidate pairs come from a grid of cells slightly larger than ``r``
    (computed in f64, so that a pair within ``r`` is never more than one cell apart); the exact f32 test decides.
    """
    n = P.shape[0]
    dev = P.device
    r32 = np.float32(r)
    r2 = torch.tensor(np.float32(r32 * r32), dtype=torch.float32, device=dev)
    cell = float(r32) * 1.001
    P64 = P.double()
    cx = torch.floor(P64[:, 0] / cell).long()
    cy = torch.floor(P64[:, 1] / cell).long()
    key = _cell_key(batch, cx, cy)
    skey, order = torch.sort(key)
    d = torch.tensor([-1, 0, 1], device=dev)
    shifts = (d[:, None] * _R + d[None, :]).reshape(-1)  # 9 neighbouring cells
    nk = key[:, None] + shifts[None, :]  # [n, 9]
    lo = torch.searchsorted(skey, nk, right=False)
    hi = torch.searchsorted(skey, nk, right=True)
    cnt = (hi - lo).reshape(-1)
    q = torch.repeat_interleave(torch.arange(n * 9, device=dev), cnt)
    starts = torch.cumsum(cnt, 0) - cnt
    pos = torch.arange(q.shape[0], device=dev) - starts[q] + lo.reshape(-1)[q]
    j = order[pos]
    i = q // 9
    ex = P[j, 0] - P[i, 0]
    ey = P[j, 1] - P[i, 1]
    d2 = ex * ex + ey * ey
    m = d2 <= r2
    i, j, d2 = i[m], j[m], d2[m]
    # lexicographic (i, d2, x_j, y_j, j): rank the points once by (x, y, index) (stable sorts, IEEE order, so
    # -0.0 == +0.0), then two stable sorts of the pairs: by that rank, then by (i, d2) packed into one int64
    # (d2 >= 0, so its f32 bit pattern orders like its value)
    prank_order = torch.argsort(P[:, 1], stable=True)
    prank_order = prank_order[torch.argsort(P[prank_order, 0], stable=True)]
    prank = torch.empty_like(prank_order)
    prank[prank_order] = torch.arange(n, device=dev)
    perm = torch.argsort(prank[j], stable=True)
    d2bits = d2.view(torch.int32).long()
    perm = perm[torch.argsort((i * (1 << 31) + d2bits)[perm], stable=True)]
    i, j = i[perm], j[perm]
    counts = torch.bincount(i, minlength=n)
    first = torch.cumsum(counts, 0) - counts
    rank = torch.arange(i.shape[0], device=dev) - first[i]
    keep = rank < ns
    out = torch.full((n, ns), -1, dtype=torch.long, device=dev)
    out[i[keep], rank[keep]] = j[keep]
    return out


def scatter_mean(x: torch.Tensor, index: torch.Tensor, n: int) -> torch.Tensor:
    """Mean of the rows of ``x`` per group ``index`` (0..n-1); every group must be non-empty."""
    s = torch.zeros((n, x.shape[1]), dtype=x.dtype, device=x.device).index_add(0, index, x)
    c = torch.bincount(index, minlength=n).to(x.dtype)
    return s / c[:, None]


def scatter_max(x: torch.Tensor, index: torch.Tensor, n: int) -> torch.Tensor:
    """Elementwise max of the rows of ``x`` per group ``index``; every group must be non-empty."""
    out = torch.zeros((n, x.shape[1]), dtype=x.dtype, device=x.device)
    return out.scatter_reduce(0, index[:, None].expand_as(x), x, reduce="amax", include_self=False)


def voxelize(P: torch.Tensor, batch: torch.Tensor, s: float):
    """MODEL.md 3.2 voxel index: ``(floor(x / s), floor(y / s))`` (f32 division) per scene.

    Returns (inverse [N] voxel slot of each point, keys [V] sorted unique packed keys, offset embedding e [N, 2]).
    """
    q = _div(P, s)
    fl = torch.floor(q)
    key = _cell_key(batch, fl[:, 0].long(), fl[:, 1].long())
    keys, inv = torch.unique(key, sorted=True, return_inverse=True)
    e = 2.0 * (q - fl) - 1.0
    return inv, keys, e


def voxelize_soft(P: torch.Tensor, batch: torch.Tensor, s: float):
    """The ``soft_voxels`` voxelisation (:data:`REF_OPTIONS`): each point on the four voxels whose centres
    surround it, with bilinear weights.

    Returns (slots [N, 4] of those voxels, weights [N, 4] summing to 1 per point, keys [V] sorted unique packed keys,
    embedding e [N, 2] = 1 - 2 |2 u - 1| of the in-voxel position u = q - floor(q), q = P / s). A voxel whose
    points all have weight 0 on it is still listed; its occupancy is 0."""
    q = _div(P, s)
    c = q - 0.5  # position in units of voxel centres
    fl = torch.floor(c)
    t = c - fl
    cx, cy = fl[:, 0].long(), fl[:, 1].long()
    corners = ((0, 0), (1, 0), (0, 1), (1, 1))
    key = torch.stack([_cell_key(batch, cx + dx, cy + dy) for dx, dy in corners], 1)
    wx = torch.stack([1.0 - t[:, 0], t[:, 0]], 1)
    wy = torch.stack([1.0 - t[:, 1], t[:, 1]], 1)
    w = torch.stack([wx[:, dx] * wy[:, dy] for dx, dy in corners], 1)
    keys, inv = torch.unique(key.reshape(-1), sorted=True, return_inverse=True)
    u = q - torch.floor(q)
    e = 1.0 - 2.0 * torch.abs(2.0 * u - 1.0)
    return inv.reshape(-1, 4), w, keys, e


def conv_neighbours(keys: torch.Tensor) -> torch.Tensor:
    """``[V, 9]`` slot of the active voxel at ``v + o_k`` (k = (dy+1)*3 + (dx+1)), or V where it is not active."""
    dev = keys.device
    nv = keys.shape[0]
    ks = []
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            ks.append(dx * _R + dy)
    nk = keys[:, None] + torch.tensor(ks, device=dev)[None, :]
    idx = torch.searchsorted(keys, nk).clamp(max=max(nv - 1, 0))
    found = keys[idx] == nk
    return torch.where(found, idx, torch.full_like(idx, nv))


# ----------------------------------------------------------------------------------------------------------------
# Network (MODEL.md section 3)
# ----------------------------------------------------------------------------------------------------------------


ACT_HOOK = None
"""Training-only observer, ``fn(module, tag, x) -> x``, applied to every activation tensor that the int8 core gives
its own scale (QUANTIZATION.md): quantization-aware training (``qat.py``) sets it; ``None`` (the default, and always
in export, golden vectors, evaluation and parity) makes :func:`_act` the identity."""


def _act(mod: nn.Module, tag: str, x: torch.Tensor) -> torch.Tensor:
    return x if ACT_HOOK is None else ACT_HOOK(mod, tag, x)


def _mean(mod: nn.Module, tag: str, m: torch.Tensor, src: torch.Tensor) -> torch.Tensor:
    """A scatter-mean ``m`` of ``src``: the int8 core rounds it to ``src``'s grid (``ACT_HOOK.mean``, if any)."""
    f = getattr(ACT_HOOK, "mean", None)
    return m if f is None else f(mod, tag, m, src)


def _like(mod: nn.Module, tag: str, x: torch.Tensor) -> torch.Tensor:
    """An addend that the int8 core requantizes to tensor ``tag``'s scale before adding (``ACT_HOOK.like``)."""
    f = getattr(ACT_HOOK, "like", None)
    return x if f is None else f(mod, tag, x)


class SubmConv(nn.Module):
    """Submanifold 3x3 conv: ``weight`` [9, Cb, Cb] ([k, out, in]), ``bias`` [Cb]; output ReLU(bias + sum)."""

    def __init__(self, c: int):
        super().__init__()
        self.weight = nn.Parameter(torch.empty(9, c, c))
        self.bias = nn.Parameter(torch.empty(c))
        bound = 1.0 / math.sqrt(9 * c)
        nn.init.uniform_(self.weight, -bound, bound)
        nn.init.uniform_(self.bias, -bound, bound)

    def forward(self, u: torch.Tensor, nbr: torch.Tensor) -> torch.Tensor:
        nv, c = u.shape
        upad = torch.cat([u, u.new_zeros(1, c)], 0)  # row nv = missing neighbour, contributes nothing
        g = upad[nbr].reshape(nv, 9 * c)  # [V, k*in]
        w = self.weight.permute(0, 2, 1).reshape(9 * c, c)  # [k*in, out]
        return torch.relu(g @ w + self.bias)


class VoxelBranch(nn.Module):
    """MODEL.md 3.2: FTP mean, projection, sparse bottleneck, voxel -> point with the in-voxel offset."""

    def __init__(self, cin: int, c: int, cb: int):
        super().__init__()
        self.proj = nn.Linear(cin, c)
        self.down = nn.Linear(c, cb)
        self.conv = SubmConv(cb)
        self.up = nn.Linear(cb, c)
        self.to_point = nn.Linear(c + 2, c)

    def forward(self, f, inv, keys, e, w=None):
        nv = keys.shape[0]
        if w is not None:
            return self.forward_soft(f, inv, w, keys, e)
        v0 = _mean(self, "v0", scatter_mean(f, inv, nv), f)
        v1 = _act(self, "v1", torch.relu(self.proj(v0)))
        u = _act(self, "u", torch.relu(self.down(v1)))
        w2 = _act(self, "w2", self.conv(u, conv_neighbours(keys)))
        v2 = _act(self, "v2", torch.relu(_like(self, "v2", v1) + _like(self, "v2", self.up(w2))))
        return torch.relu(self.to_point(torch.cat([v2[inv], e], 1)))

    def forward_soft(self, f, inv, w, keys, e):
        """``soft_voxels``: ``inv`` [N, 4] voxel slots, ``w`` [N, 4] bilinear weights (:func:`voxelize_soft`)."""
        nv, c = keys.shape[0], f.shape[1]
        flat = inv.reshape(-1)
        wsum = w.new_zeros(nv).index_add(0, flat, w.reshape(-1))
        fs = f.new_zeros(nv, c).index_add(0, flat, (w[..., None] * f[:, None, :]).reshape(-1, c))
        v0 = fs / wsum.clamp(min=1.0)[:, None]
        v1 = torch.relu(self.proj(v0))
        u = torch.relu(self.down(v1)) * wsum.clamp(max=1.0)[:, None]
        w2 = self.conv(u, conv_neighbours(keys))
        v2 = torch.relu(v1 + self.up(w2))
        vp = (w[..., None] * v2[inv]).sum(1)
        return torch.relu(self.to_point(torch.cat([vp, e], 1)))


ABLATIONS = ("no_point", "no_voxel", "no_mil", "no_pool")
"""Training-only ablations of the paper's component table (``TPCN(cfg, ablate=...)``; never exported):
``no_point`` / ``no_voxel`` replace that branch's output by zeros before the fusion; ``no_mil`` replaces multi-interval
learning by the plain per-point layer ``Ft0 = ReLU(Linear_0(S))``, ``O = [Ft0 ; Ft0]`` (same widths, no instance-time
grouping); ``no_pool`` replaces the instance max-pool ``Q`` by zeros."""


class Temporal(nn.Module):
    """MODEL.md 3.3: multi-interval learning, instance max pooling, output Linear(4Cm -> C)."""

    def __init__(self, c: int, cm: int, intervals: list[int], ablate=frozenset()):
        super().__init__()
        self.no_mil, self.no_pool = "no_mil" in ablate, "no_pool" in ablate
        self.intervals = list(intervals)
        self.mil = nn.ModuleList([nn.Linear(c if j == 0 else 2 * cm, cm) for j in range(len(intervals))])
        self.out = nn.Linear(4 * cm, c)

    def forward(self, s, ins, kt, n_ins):
        o = s
        if self.no_mil:
            ft = torch.relu(self.mil[0](s))
            o = torch.cat([ft, ft], 1)
        for j, (lin, t) in enumerate(zip(self.mil if not self.no_mil else [], self.intervals)):
            ft = _act(self, f"ft{j}", torch.relu(lin(o)))
            key = ins * 4096 + torch.div(kt, t, rounding_mode="floor")
            _, grp = torch.unique(key, return_inverse=True)
            ng = int(grp.max()) + 1 if grp.numel() else 0
            g = _mean(self, f"g{j}", scatter_mean(ft, grp, ng), ft)
            o = torch.cat([g[grp], ft], 1)
        q = scatter_max(o, ins, n_ins) if not self.no_pool else o.new_zeros(n_ins, o.shape[1])
        return _act(self, "out", torch.relu(self.out(torch.cat([q[ins], o], 1))))


class Block(nn.Module):
    """One TPCN block: spatial module (point + voxel branch, fusion) then temporal module."""

    def __init__(self, cin: int, cfg: dict, b: int, ablate=frozenset()):
        super().__init__()
        self.no_point, self.no_voxel = "no_point" in ablate, "no_voxel" in ablate
        c, cb, cm = cfg["width"], cfg["bottleneck"], cfg["temporal"]
        self.radius = float(cfg["radii"][b])
        self.voxel_size = float(cfg["voxel_sizes"][b])
        self.nsample = int(cfg["nsample"])
        self.point = nn.Linear(2 + cin, c)
        self.voxel = VoxelBranch(cin, c, cb)
        self.fuse = nn.Linear(2 * c, c)
        self.temporal = Temporal(c, cm, cfg["intervals"], ablate)

    def point_branch(self, f, P, nbr):
        n, ns = nbr.shape
        # empty slots repeat the point itself (always a neighbour): the max is unchanged
        own = torch.arange(n, device=P.device)[:, None].expand(n, ns)
        jj = torch.where(nbr >= 0, nbr, own)
        off = _div(P[jj] - P[:, None, :], self.radius)  # [n, ns, 2]: (ex / r, ey / r)
        w = self.point.weight
        # Wp [off ; F_j] + bp, with the feature part computed once per point (same value, other summation order)
        pre = f @ w[:, 2:].t()
        h = torch.relu(off @ w[:, :2].t() + pre[jj] + self.point.bias)
        return h.max(1).values

    def forward(self, f, x, geo):
        nbr, inv, keys, e = geo[:4]
        pt = self.point_branch(f, x["positions"], nbr)
        vx = self.voxel(f, inv, keys, e, geo[4] if len(geo) > 4 else None)
        if self.no_point:
            pt = torch.zeros_like(pt)
        if self.no_voxel:
            vx = torch.zeros_like(vx)
        # pt and vx share one int8 scale (QUANTIZATION.md, concatenation)
        s = _act(self, "s", torch.relu(self.fuse(_act(self, "pv", torch.cat([pt, vx], 1)))))
        out = self.temporal(s, x["instance"], x["key_frame"], x["n_instances"])
        return s, out


class Head(nn.Module):
    """MODEL.md 3.4: MLP on the per-instance mean, K*T*2 offsets and K displacement predictions."""

    def __init__(self, cfg: dict):
        super().__init__()
        c, h = cfg["width"], cfg["head"]
        self.k, self.t = cfg["modes"], cfg["horizon"]
        self.history = head_option(cfg, "head_history")
        self.frames = head_option(cfg, "head_frames")
        self.n_hist = cfg["history"]
        extra = (3 * cfg["history"] if self.history else 0) + self.frames * cfg["history"]
        self.frame = nn.Linear(c, self.frames) if self.frames else None
        self.fc1 = nn.Linear(c + extra, h)
        self.fc2 = nn.Linear(h, h)
        self.traj = nn.Linear(h, self.k * self.t * 2)
        self.disp = nn.Linear(h, self.k)
        self.score = nn.Linear(h, self.k) if head_option(cfg, "mode_scores") else None

    def forward(self, g, hist=None, slots=None):
        """``g`` [A, C] pooled features (and ``hist`` [A, 3H] with ``head_history``, ``slots`` [A, H, C] block-4
        features per observed frame with ``head_frames``, valid [A, H]) -> traj [A, K, T, 2] (the agent's frame with
        ``head_history``), disp [A, K], score [A, K] logits or None."""
        parts = [g]
        if self.history:
            parts.append(hist)
        if self.frames:
            sf, valid = slots
            parts.append((torch.relu(self.frame(sf)) * valid[..., None]).reshape(len(g), -1))
        g = torch.cat(parts, 1)
        h1 = _act(self, "h1", torch.relu(self.fc1(g)))
        h = _act(self, "h2", torch.relu(self.fc2(h1)))
        score = self.score(h) if self.score is not None else None
        return self.traj(h).reshape(-1, self.k, self.t, 2), self.disp(h), score


class TPCN(nn.Module):
    """The network of MODEL.md section 3 on a collated batch (:func:`collate`)."""

    def __init__(self, cfg: dict, ablate=()):
        super().__init__()
        check_config(cfg)
        bad = [x for x in ablate if x not in ABLATIONS]
        if bad:
            raise ValueError(f"unknown ablation(s) {bad}; known: {list(ABLATIONS)}")
        self.ablate = frozenset(ablate)
        self.cfg = json.loads(json.dumps(cfg))
        c = cfg["width"]
        self.blocks = nn.ModuleList([Block(8 if b == 0 else c, cfg, b, self.ablate) for b in range(4)])
        self.head = Head(cfg)
        self.reset_parameters()

    def reset_parameters(self) -> None:
        """He (Kaiming) initialisation of every layer followed by a ReLU, zero biases; PyTorch's default (which shrinks
        the activations by about 2.4x per ReLU layer) leaves the ~40 layers between input and head with a vanishing
        signal. The output layers (head.traj, head.disp) keep PyTorch's default small init."""
        for name, mod in self.named_modules():
            if isinstance(mod, nn.Linear) and name not in ("head.traj", "head.disp", "head.score"):  # head.frame too
                nn.init.kaiming_normal_(mod.weight, nonlinearity="relu")
                nn.init.zeros_(mod.bias)
            elif isinstance(mod, SubmConv):
                # about 3 of the 9 neighbours are active on lane-like data
                nn.init.normal_(mod.weight, 0.0, math.sqrt(2.0 / (3 * mod.weight.shape[2])))
                nn.init.zeros_(mod.bias)

    def geometry(self, x: dict):
        """Per-block neighbour lists and voxelisations (depend on positions only)."""
        geo = []
        soft = self.cfg.get("soft_voxels", 0)
        for blk in self.blocks:
            nbr = ball_query(x["positions"], x["batch"], blk.radius, blk.nsample)
            if soft:
                inv, w, keys, e = voxelize_soft(x["positions"], x["batch"], blk.voxel_size)
                geo.append((nbr, inv, keys, e, w))
            else:
                inv, keys, e = voxelize(x["positions"], x["batch"], blk.voxel_size)
                geo.append((nbr, inv, keys, e))
        return geo

    def forward(self, x: dict, return_blocks: bool = False):
        """``traj`` [A, K, T, 2] (offsets from the anchors, local frame, mode order of the head) and ``disp`` [A, K];
        with ``return_blocks`` also the list of (S_b, F_{b+1}) per block. :meth:`run` also gives the mode scores."""
        out = self.run(x, return_blocks)
        if return_blocks:
            return out["traj"], out["disp"], out["blocks"]
        return out["traj"], out["disp"]

    def run(self, x: dict, return_blocks: bool = False) -> dict:
        """The forward pass as a dict: ``traj``, ``disp``, ``score`` (logits [A, K], or None without
        ``mode_scores``) and with ``return_blocks`` ``blocks``. With ``head_history`` the head's agent-frame
        trajectory is rotated to the local frame here (``w = (c*tx - s*ty, s*tx + c*ty)``)."""
        geo = self.geometry(x)
        f = x["features"]
        blocks = []
        for blk, g in zip(self.blocks, geo):
            s, f = blk(f, x, g)
            if return_blocks:
                blocks.append((s, f))
        gm = _mean(self, "gm", scatter_mean(f, x["instance"], x["n_instances"]), f)
        slots = frame_slots(f, x, self.cfg["history"]) if self.head.frames else None
        traj, disp, score = self.head(gm[x["agent_instance"]], x.get("history"), slots)
        if self.head.history:
            traj = agent_to_local(traj, x["head_rot"])
        out = {"traj": traj, "disp": disp, "score": score}
        if return_blocks:
            out["blocks"] = blocks
        return out


def agent_to_local(traj: torch.Tensor, rot: torch.Tensor) -> torch.Tensor:
    """Agent-frame trajectories [A, K, T, 2] -> the local frame: ``(c*tx - s*ty, s*tx + c*ty)`` with each agent's
    ``rot`` [A, 2] = (c, s) (``head_history``)."""
    c, s = rot[:, None, None, 0], rot[:, None, None, 1]
    return torch.stack([c * traj[..., 0] - s * traj[..., 1], s * traj[..., 0] + c * traj[..., 1]], -1)


def frame_slots(f: torch.Tensor, x: dict, history: int):
    """Block-4 features of each forecast agent's point at each observed frame: ([A, history, C], valid [A, history]);
    an agent has at most one point per frame (MODEL.md section 1), missing frames are zeros."""
    n_ins = x["n_instances"]
    slot = torch.zeros(n_ins * history, f.shape[1], dtype=f.dtype, device=f.device)
    valid = torch.zeros(n_ins * history, dtype=f.dtype, device=f.device)
    kt = x["key_frame"].clamp(0, history - 1)
    idx = x["instance"] * history + kt
    agent_pt = x["features"][:, 7] == 0  # lane points (is_lane) stay out
    slot[idx[agent_pt]] = f[agent_pt]
    valid[idx[agent_pt]] = 1.0
    slot = slot.reshape(n_ins, history, -1)[x["agent_instance"]]
    return slot, valid.reshape(n_ins, history)[x["agent_instance"]]


def postprocess(traj: np.ndarray, disp: np.ndarray, inp: SceneInput, score: np.ndarray | None = None):
    """One scene: modes sorted by disp (stable; by descending ``score`` where given), anchor added (local f32) and
    world f64.

    Returns (disp_sorted [A, K] f32, traj_local [A, K, T, 2] f32, traj_world [A, K, T, 2] f64, order [A, K])."""
    disp = np.asarray(disp, dtype=np.float32)
    key = disp if score is None else -np.asarray(score, dtype=np.float32)
    order = np.argsort(key, axis=1, kind="stable")
    d = np.take_along_axis(disp, order, 1)
    tr = np.take_along_axis(np.asarray(traj, dtype=np.float32), order[:, :, None, None], 1)
    local = (tr + inp.anchor[:, None, None, :]).astype(np.float32)
    world = to_world(local, inp.origin, inp.rotation)
    return d, local, world, order


def fast_malloc() -> None:
    """Keep freed memory in the process (glibc): the large per-batch tensors otherwise cost a page fault per 4 KB
    on every allocation, which dominated CPU training time. No effect where glibc's mallopt is unavailable."""
    try:
        import ctypes

        libc = ctypes.CDLL("libc.so.6")
        libc.mallopt(-3, 1 << 25)  # M_MMAP_THRESHOLD (32 MiB, the 64-bit maximum)
        libc.mallopt(-1, (1 << 31) - 1)  # M_TRIM_THRESHOLD
    except (OSError, AttributeError):
        pass


def load_weights(path: str, device="cpu") -> TPCN:
    """A model from a checkpoint (``.pt``, from train.py) or exported safetensors (with ``tpcn.config``)."""
    if str(path).endswith(".safetensors"):
        from safetensors import safe_open
        from safetensors.torch import load_file

        with safe_open(path, "pt") as f:
            meta = f.metadata() or {}
        if "tpcn.config" not in meta:
            raise ValueError(f"{path}: metadata lacks tpcn.config")
        cfg = json.loads(meta["tpcn.config"])
        check_config(cfg)  # as written: no upgrade of an exported config
        model = TPCN(cfg)
        sd = load_file(path)
        model.load_state_dict(sd, strict=True)
    else:
        ck = torch.load(path, map_location="cpu", weights_only=False)
        model = TPCN(upgrade_config(ck["config"]), ablate=ck.get("ablate", ()))
        model.load_state_dict(ck["model"], strict=True)
    return model.to(device).eval()
