"""Dataset files (docs/DATA.md, ``.tpcnd``) -> model input and supervision, with the paper's augmentation.

A ``.tpcnd`` file is safetensors with CSR-style offsets; :class:`Dataset` reads it with
``safetensors.numpy.load_file`` and hands out :class:`Scene` objects (offsets made local to the scene).

Supervision (:func:`make_sample`): for every forecast agent (target first, then the other agents in canonical order,
as the head outputs them) the 30 future positions in the scene's local frame relative to the agent's anchor, and a
mask that is true only for agents with all 30 future frames 20..49.

Augmentation (:func:`augment`, train time only, seeded by the caller's ``numpy.random.Generator``), as the paper:
global scaling by a factor uniform in [0.8, 1.25] about the target's t = 19 point (observed and future points, map
included), point dropout keeping each observed point with probability 0.9 and position noise N(0, 0.2 m) per
coordinate on observed points. The target's t = 19 point (the origin of the local frame) is never dropped nor moved.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace

import numpy as np
from safetensors import safe_open
from safetensors.numpy import load_file

import model as M

T_FUTURE = 30
OBSERVED_FRAMES = np.arange(0, 20, dtype=np.int32)
FUTURE_FRAMES = np.arange(20, 50, dtype=np.int32)


@dataclass
class Scene:
    """One scene; ``point_offsets`` / ``future_offsets`` are local (start at 0)."""

    id: int
    name: str
    kind: np.ndarray  # [I] u8
    track: np.ndarray  # [I] i64
    point_offsets: np.ndarray  # [I+1] i64
    xy: np.ndarray  # [P, 2] f64 world
    frame: np.ndarray  # [P] i32
    future_offsets: np.ndarray  # [I+1] i64
    future_xy: np.ndarray  # [Q, 2] f64
    future_frame: np.ndarray  # [Q] i32

    def target(self) -> int:
        """Index of the target instance."""
        t = np.nonzero(self.kind == M.KIND_TARGET)[0]
        if len(t) != 1:
            raise ValueError(f"scene {self.id}: {len(t)} targets")
        return int(t[0])

    def future_of(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        a, b = int(self.future_offsets[i]), int(self.future_offsets[i + 1])
        return self.future_xy[a:b], self.future_frame[a:b]

    def observed_of(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        a, b = int(self.point_offsets[i]), int(self.point_offsets[i + 1])
        return self.xy[a:b], self.frame[a:b]

    def fully_observed(self, i: int) -> bool:
        """Instance ``i`` has all 20 observed frames and all 30 future frames (the history MLP's training agents)."""
        return bool(np.array_equal(self.observed_of(i)[1], OBSERVED_FRAMES)
                    and np.array_equal(self.future_of(i)[1], FUTURE_FRAMES))


class Dataset:
    """All scenes of one ``.tpcnd`` file (docs/DATA.md)."""

    TENSORS = {
        "scene_offsets": np.int64,
        "scene_id": np.int64,
        "instance_kind": np.uint8,
        "instance_track": np.int64,
        "point_offsets": np.int64,
        "point_xy": np.float64,
        "point_frame": np.int32,
        "future_offsets": np.int64,
        "future_xy": np.float64,
        "future_frame": np.int32,
    }

    def __init__(self, path: str):
        self.path = str(path)
        t = load_file(self.path)
        with safe_open(self.path, "np") as f:
            self.metadata = f.metadata() or {}
        if self.metadata.get("format") != "tpcn-dataset":
            raise ValueError(f"{path}: metadata `format` is not \"tpcn-dataset\"")
        for name, dt in self.TENSORS.items():
            if name not in t:
                raise ValueError(f"{path}: tensor `{name}` is missing")
            if t[name].dtype != dt:
                raise ValueError(f"{path}: tensor `{name}` has dtype {t[name].dtype}, expected {np.dtype(dt)}")
        self.t = t
        so = t["scene_offsets"]
        if len(so) < 1 or so[0] != 0 or so[-1] != len(t["instance_kind"]) or np.any(np.diff(so) < 0):
            raise ValueError(f"{path}: tensor `scene_offsets` is not a valid offset array")
        for off, arr in (("point_offsets", "point_frame"), ("future_offsets", "future_frame")):
            o = t[off]
            if len(o) != len(t["instance_kind"]) + 1 or o[0] != 0 or o[-1] != len(t[arr]) or np.any(np.diff(o) < 0):
                raise ValueError(f"{path}: tensor `{off}` is not a valid offset array")
        names = self.metadata.get("names")
        self.names = json.loads(names) if names else None

    def __len__(self) -> int:
        return len(self.t["scene_id"])

    def scene(self, s: int) -> Scene:
        if not 0 <= s < len(self):
            raise IndexError(f"{self.path}: scene {s} out of range (0..{len(self)})")
        t = self.t
        a, b = int(t["scene_offsets"][s]), int(t["scene_offsets"][s + 1])
        po = t["point_offsets"][a : b + 1]
        fo = t["future_offsets"][a : b + 1]
        return Scene(
            id=int(t["scene_id"][s]),
            name=self.names[s] if self.names and s < len(self.names) else "",
            kind=t["instance_kind"][a:b],
            track=t["instance_track"][a:b],
            point_offsets=po - po[0],
            xy=t["point_xy"][po[0] : po[-1]],
            frame=t["point_frame"][po[0] : po[-1]],
            future_offsets=fo - fo[0],
            future_xy=t["future_xy"][fo[0] : fo[-1]],
            future_frame=t["future_frame"][fo[0] : fo[-1]],
        )


def augment(
    scene: Scene,
    rng: np.random.Generator,
    scale=(0.8, 1.25),
    keep: float = 0.9,
    noise: float = 0.2,
    mirror: bool = False,
) -> Scene:
    """The paper's augmentation (module docstring); returns a new scene, ``scene`` is unchanged.

    With ``mirror`` (not in the paper; issue 12's lever), half of the scenes are also reflected about the horizontal
    world line through the target's t = 19 point (y -> 2 o_y - y, observed and future points, map included): a
    left-hand-traffic copy of the scene. The draw comes after the paper's draws, so ``mirror=False`` reproduces
    earlier runs exactly."""
    ti = scene.target()
    txy, tfr = scene.observed_of(ti)
    k_now = int(np.nonzero(tfr == M.NOW)[0][0])
    now_index = int(scene.point_offsets[ti]) + k_now
    o = scene.xy[now_index].copy()
    sc = rng.uniform(scale[0], scale[1])
    xy = o + sc * (scene.xy - o)
    fxy = o + sc * (scene.future_xy - o)
    xy = xy + rng.normal(0.0, noise, size=xy.shape)
    xy[now_index] = o
    kp = rng.random(len(xy)) < keep
    kp[now_index] = True
    if mirror and rng.random() < 0.5:
        xy[:, 1] = 2.0 * o[1] - xy[:, 1]
        fxy = fxy.copy()
        fxy[:, 1] = 2.0 * o[1] - fxy[:, 1]
    inst_of = np.repeat(np.arange(len(scene.kind)), np.diff(scene.point_offsets))
    counts = np.bincount(inst_of[kp], minlength=len(scene.kind))
    po = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    return replace(scene, xy=xy[kp], frame=scene.frame[kp], point_offsets=po, future_xy=fxy)


def retarget_candidates(scene: Scene, min_move: float = 0.0) -> np.ndarray:
    """Agents that could be the target: kind agent, all 20 observed frames and all 30 future frames (the history
    MLP's training set), and with ``min_move`` > 0 a world distance of at least that many metres between their t = 0
    and t = 49 points (moving agents only)."""
    out = []
    for i in map(int, np.nonzero(scene.kind == M.KIND_AGENT)[0]):
        if not scene.fully_observed(i):
            continue
        if min_move > 0 and np.hypot(*(scene.future_of(i)[0][-1] - scene.observed_of(i)[0][0])) < min_move:
            continue
        out.append(i)
    return np.array(out, dtype=np.int64)


def retarget(scene: Scene, rng: np.random.Generator, p: float, min_move: float = 0.0) -> Scene:
    """Issue 12's lever (not the paper's): with probability ``p`` make a uniformly drawn candidate agent
    (:func:`retarget_candidates`) the scene's target and the old target an ordinary agent, so the scene is seen from
    that agent's frame (MODEL.md section 2 recomputes the frame and the crop). A scene without candidates, or one
    not drawn, is returned unchanged. Exactly one uniform draw is made (two when drawn), from ``rng`` only."""
    if rng.random() >= p:
        return scene
    cand = retarget_candidates(scene, min_move)
    if len(cand) == 0:
        return scene
    new = int(cand[rng.integers(len(cand))])
    kind = scene.kind.copy()
    kind[scene.target()] = M.KIND_AGENT
    kind[new] = M.KIND_TARGET
    return replace(scene, kind=kind)


@dataclass
class Sample:
    """A preprocessed scene with its supervision (agent order = the head's output order)."""

    inp: M.SceneInput
    gt: np.ndarray  # [A, T, 2] f32, local frame, relative to each agent's anchor
    mask: np.ndarray  # [A] bool, supervised: all 30 future frames known (or, with ``partial``, at least one)
    is_target: np.ndarray  # [A] bool
    gt_world: np.ndarray  # [A, T, 2] f64 (zeros where ``full`` is false)
    full: np.ndarray = None  # [A] bool, all 30 future frames known (the metrics use only these)
    fmask: np.ndarray = None  # [A, T] bool, future frame known (gt is zero elsewhere)


def make_sample(scene: Scene, crop: float = 48.0, partial: bool = False) -> Sample:
    """Preprocess ``scene`` (MODEL.md section 2) and attach the supervision.

    With ``partial`` (issue 12's lever) an agent with only some of the 30 future frames is supervised too, on the
    frames it has (``fmask``); without it only agents with all 30 frames are (MODEL.md section 4)."""
    inp = M.preprocess(scene, crop)
    a = len(inp.agent_instance)
    gt = np.zeros((a, T_FUTURE, 2), dtype=np.float32)
    gtw = np.zeros((a, T_FUTURE, 2), dtype=np.float64)
    full = np.zeros(a, dtype=bool)
    fmask = np.zeros((a, T_FUTURE), dtype=bool)
    for k, ins in enumerate(inp.agent_instance):
        src = int(inp.instance_source[ins])
        fxy, ffr = scene.future_of(src)
        if len(ffr) == T_FUTURE and np.array_equal(ffr, FUTURE_FRAMES):
            full[k] = True
            fmask[k] = True
            gtw[k] = fxy
            gt[k] = M.to_local(fxy, inp.origin, inp.rotation) - inp.anchor[k][None, :]
        elif partial and len(ffr):
            ok = (ffr >= FUTURE_FRAMES[0]) & (ffr <= FUTURE_FRAMES[-1])
            if ok.any():
                t = ffr[ok] - FUTURE_FRAMES[0]
                fmask[k, t] = True
                gt[k, t] = M.to_local(fxy[ok], inp.origin, inp.rotation) - inp.anchor[k][None, :]
    mask = fmask.any(axis=1) if partial else full.copy()
    is_target = np.zeros(a, dtype=bool)
    is_target[0] = True
    return Sample(inp=inp, gt=gt, mask=mask, is_target=is_target, gt_world=gtw, full=full, fmask=fmask)
