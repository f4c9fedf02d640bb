"""The reference's forward pass split into index work and dense work, for ``bench.py --peers`` (issue 22).

:func:`run_split` computes exactly :meth:`model.TPCN.run` (no ``ACT_HOOK``, no ablation, no ``head_frames``) but
calls the dense work through :class:`DenseParts`, so that only the dense sub-modules can be swapped for a peer
runtime (``torch.compile``, ONNX Runtime) while the index work stays eager PyTorch:

* index work (eager, data-dependent shapes): the ball query, the voxel hashing (``voxelize``,
  ``conv_neighbours``), every ``torch.unique`` of the instance-time keys, every scatter (``scatter_mean``,
  ``scatter_max``), every gather (``pre[jj]``, ``P[jj]``, the conv's ``upad[nbr]``, ``v2[inv]``, ``g[grp]``,
  ``q[ins]``, the head's agent rows) and the concatenations of gathered tensors;
* dense work (per block, 8 sub-modules; shapes vary only in the row counts): ``d1`` (the point layer's feature
  part and the voxel ``proj``/``down`` layers), ``d2`` (the 3x3 sparse conv's product on the gathered rows, ``up``
  and the residual), ``d3`` (the point layer on the gathered neighbours and its max, ``to_point``, ``fuse``,
  ``mil[0]``), ``mil[1..4]`` and ``out``; then the head (MLP, and with ``head_history`` the rotation to the local
  frame).

Each dense sub-module's forward is the same tensor code as in ``model.py``, on the same parameters, so the eager
split gives bit-identical outputs (checked by ``bench.py``).
"""

from __future__ import annotations

import os
import sys
import time

import numpy as np
import torch
from torch import nn

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import model as M  # noqa: E402


class D1(nn.Module):
    """``f``, ``v0`` -> the point layer's feature part ``pre`` [N, C], ``v1`` [V, C], ``u`` [V, Cb]."""

    def __init__(self, blk: M.Block):
        super().__init__()
        self.point, self.proj, self.down = blk.point, blk.voxel.proj, blk.voxel.down

    def forward(self, f, v0):
        pre = f @ self.point.weight[:, 2:].t()
        v1 = torch.relu(self.proj(v0))
        u = torch.relu(self.down(v1))
        return pre, v1, u


class D2(nn.Module):
    """The gathered conv rows ``g`` [V, 9, Cb] and ``v1`` -> ``v2`` [V, C] (conv product, ``up``, residual)."""

    def __init__(self, blk: M.Block):
        super().__init__()
        self.conv, self.up = blk.voxel.conv, blk.voxel.up

    def forward(self, g, v1):
        nv, _, c = g.shape
        w = self.conv.weight.permute(0, 2, 1).reshape(9 * c, c)
        w2 = torch.relu(g.reshape(nv, 9 * c) @ w + self.conv.bias)
        return torch.relu(v1 + self.up(w2))


class D3(nn.Module):
    """Offsets ``off`` [N, ns, 2], gathered ``pre[jj]`` [N, ns, C], ``v2[inv]`` [N, C], ``e`` [N, 2] -> ``s``,
    ``Ft0``."""

    def __init__(self, blk: M.Block):
        super().__init__()
        self.point, self.to_point, self.fuse = blk.point, blk.voxel.to_point, blk.fuse
        self.mil0 = blk.temporal.mil[0]

    def forward(self, off, prej, v2i, e):
        w = self.point.weight
        h = torch.relu(off @ w[:, :2].t() + prej + self.point.bias)
        pt = h.max(1).values
        vx = torch.relu(self.to_point(torch.cat([v2i, e], 1)))
        s = torch.relu(self.fuse(torch.cat([pt, vx], 1)))
        return s, torch.relu(self.mil0(s))


class ReluLinear(nn.Module):
    """``ReLU(lin(x))`` (a MIL layer)."""

    def __init__(self, lin: nn.Linear):
        super().__init__()
        self.lin = lin

    def forward(self, o):
        return torch.relu(self.lin(o))


class Out(nn.Module):
    """The temporal output: ``ReLU(out([q[ins] ; O]))``."""

    def __init__(self, lin: nn.Linear):
        super().__init__()
        self.lin = lin

    def forward(self, qi, o):
        return torch.relu(self.lin(torch.cat([qi, o], 1)))


class HeadPart(nn.Module):
    """The head on the agents' pooled rows (and history, heading): traj [A, K, T, 2] local, disp, score (or disp)."""

    def __init__(self, head: M.Head):
        super().__init__()
        self.head = head

    def forward(self, g, hist, rot):
        traj, disp, score = self.head(g, hist if self.head.history else None)
        if self.head.history:
            traj = M.agent_to_local(traj, rot)
        return traj, disp, score if score is not None else disp


class DenseParts:
    """The dense sub-modules of a TPCN model, as callables: ``blocks[b]`` a dict (``d1``, ``d2``, ``d3``, ``mil`` a
    list for intervals 1.., ``out``), ``head``. :meth:`map` replaces each by ``fn(name, module)``."""

    def __init__(self, model: M.TPCN):
        if model.ablate or model.head.frames:
            raise ValueError("--peers: a model without ablations or head_frames")
        self.blocks = []
        for blk in model.blocks:
            t = blk.temporal
            self.blocks.append(
                {"d1": D1(blk), "d2": D2(blk), "d3": D3(blk), "mil": [ReluLinear(m) for m in t.mil[1:]],
                 "out": Out(t.out)}
            )
        self.head = HeadPart(model.head)

    def named(self):
        for b, p in enumerate(self.blocks):
            yield f"b{b}.d1", p["d1"]
            yield f"b{b}.d2", p["d2"]
            yield f"b{b}.d3", p["d3"]
            for j, m in enumerate(p["mil"]):
                yield f"b{b}.mil{j + 1}", m
            yield f"b{b}.out", p["out"]
        yield "head", self.head

    def map(self, fn) -> "DenseParts":
        new = object.__new__(DenseParts)
        new.blocks = [
            {"d1": fn(f"b{b}.d1", p["d1"]), "d2": fn(f"b{b}.d2", p["d2"]), "d3": fn(f"b{b}.d3", p["d3"]),
             "mil": [fn(f"b{b}.mil{j + 1}", m) for j, m in enumerate(p["mil"])], "out": fn(f"b{b}.out", p["out"])}
            for b, p in enumerate(self.blocks)
        ]
        new.head = fn("head", self.head)
        return new


def run_split(model: M.TPCN, parts: DenseParts, x: dict):
    """``(traj, disp)`` of :meth:`model.TPCN.run` with the dense work through ``parts``."""
    geo = model.geometry(x)
    P = x["positions"]
    ins, kt, n_ins = x["instance"], x["key_frame"], x["n_instances"]
    f = x["features"]
    for blk, (nbr, inv, keys, e), p in zip(model.blocks, geo, parts.blocks):
        nv = keys.shape[0]
        v0 = M.scatter_mean(f, inv, nv)
        pre, v1, u = p["d1"](f, v0)
        # point branch gathers (as Block.point_branch)
        n, ns = nbr.shape
        own = torch.arange(n, device=P.device)[:, None].expand(n, ns)
        jj = torch.where(nbr >= 0, nbr, own)
        off = M._div(P[jj] - P[:, None, :], blk.radius)
        # conv gather (as SubmConv.forward)
        cb = u.shape[1]
        upad = torch.cat([u, u.new_zeros(1, cb)], 0)
        g = upad[M.conv_neighbours(keys)]
        v2 = p["d2"](g, v1)
        s, ft = p["d3"](off, pre[jj], v2[inv], e)
        # temporal (as Temporal.forward)
        intervals = blk.temporal.intervals
        for j, t in enumerate(intervals):
            key = ins * 4096 + torch.div(kt, t, rounding_mode="floor")
            _, grp = torch.unique(key, return_inverse=True)
            ng = int(grp.max()) + 1 if grp.numel() else 0
            gj = M.scatter_mean(ft, grp, ng)
            o = torch.cat([gj[grp], ft], 1)
            if j + 1 < len(intervals):
                ft = p["mil"][j](o)
        q = M.scatter_max(o, ins, n_ins)
        f = p["out"](q[ins], o)
    gm = M.scatter_mean(f, ins, n_ins)
    traj, disp, _ = parts.head(gm[x["agent_instance"]], x["history"], x["head_rot"])
    return traj, disp


# ----------------------------------------------------------------------------------------------------------------
# Peers
# ----------------------------------------------------------------------------------------------------------------


def compiled_parts(parts: DenseParts, only: str | None = None) -> DenseParts:
    """Every dense sub-module (or those whose name ends with ``only``) under ``torch.compile(dynamic=True)``
    (inductor, CPU; the others stay eager); compiled lazily on first call."""
    return parts.map(lambda name, m: torch.compile(m, dynamic=True) if only is None or name.endswith(only) else m)


def _example(model: M.TPCN, x: dict):
    """The inputs each dense sub-module receives on batch ``x`` (eager), by name."""
    got = {}
    parts = DenseParts(model)

    def rec(name, m):
        def call(*args):
            got[name] = tuple(a.clone() for a in args)
            return m(*args)

        return call

    run_split(model, parts.map(rec), x)
    return got


class OrtPart:
    """One ONNX Runtime session (CPU EP, 1 intra-op and 1 inter-op thread, sequential) called like the module."""

    def __init__(self, path: str, n_out: int):
        import onnxruntime as ort

        so = ort.SessionOptions()
        so.intra_op_num_threads = 1
        so.inter_op_num_threads = 1
        so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        self.sess = ort.InferenceSession(path, so, providers=["CPUExecutionProvider"])
        self.inputs = [i.name for i in self.sess.get_inputs()]
        self.n_out = n_out

    def __call__(self, *args):
        feeds = {k: a.numpy() for k, a in zip(self.inputs, args)}
        outs = [torch.from_numpy(o) for o in self.sess.run(None, feeds)]
        return outs[0] if self.n_out == 1 else tuple(outs)


def onnx_parts(model: M.TPCN, x: dict, outdir: str) -> tuple[DenseParts, dict]:
    """Every dense sub-module exported to ONNX (row dimensions dynamic) into ``outdir`` and run by ONNX Runtime.

    ``x`` (a collated batch) gives the example inputs. Returns the parts and info (exporter, opset, seconds)."""
    ex = _example(model, x)
    parts = DenseParts(model)
    t0 = time.perf_counter()
    info = {}

    def export(name, m):
        args = ex[name]
        path = os.path.join(outdir, name + ".onnx")
        # dimension 0 of every input is a row count (points, voxels, agents); nothing else varies
        names = [f"in{i}" for i in range(len(args))]
        with torch.no_grad():
            outs = m(*args)
        n_out = 1 if isinstance(outs, torch.Tensor) else len(outs)
        onames = [f"out{i}" for i in range(n_out)]
        dyn = {k: {0: "rows_" + k} for k in names}
        dyn.update({k: {0: "orows_" + k} for k in onames})
        with torch.no_grad():
            torch.onnx.export(m, args, path, input_names=names, output_names=onames, dynamic_axes=dyn,
                              dynamo=False, opset_version=17)
        info.setdefault("exporter", "torchscript (dynamo=False), opset 17")
        return OrtPart(path, n_out)

    out = parts.map(export)
    info["export_s"] = time.perf_counter() - t0
    return out, info
