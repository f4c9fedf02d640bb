"""Latency of the PyTorch reference on the scenes the Rust core is benchmarked on, and the ratio (docs/PERFORMANCE.md).

One process, one machine, one run: ``tpcn-tools bench`` runs first (it writes the exact scenes it timed, after its
point filter, limit and tiling, with ``--save-scenes``), then the reference forecasts the same scenes on one CPU
thread under ``torch.inference_mode`` after a warm-up, and the script prints both and their ratio.

    python tools/reference/bench.py --weights models/av1-agents.safetensors --data $DATA/av1_val.tpcnd \\
        --tools target/release/tpcn-tools --blob models/default.tpcn

Timed per scene, as the core's ``Engine::predict``: preprocessing (``model.preprocess``), batching
(``model.collate``), the network, and the postprocessing to sorted world trajectories (``model.postprocess``);
``forward_*`` is the network alone. ``--clock cpu`` times both sides by their thread's CPU time instead of elapsed
time (for a machine other jobs share: preemption then costs nothing). Without ``--tools`` only the reference is timed, on ``--data`` itself.

``--peers`` also times, on the same scenes in the same run, the fastest PyTorch peers of the core, one thread each,
interleaved scene by scene (the order rotates) with eager PyTorch: (1) the reference with its dense sub-modules
under ``torch.compile(dynamic=True)`` (inductor; the index work, i.e. ball query, voxel hashing, unique, scatters
and gathers, left eager; the split is ``peers.py``'s), (1b) ``compile_d3``: only the largest dense sub-module of
each block (the point layer on the gathered neighbours and its max, ``to_point``, ``fuse``, ``mil[0]``) compiled,
the small Linear layers eager (on CPU each compiled call costs more than such a layer itself), (2) the same dense
sub-modules exported to ONNX (row dimensions dynamic) and run by ONNX Runtime (CPU execution provider, 1 intra-op
and 1 inter-op thread), index work still eager torch. Compilation and export are not timed (their seconds are
printed); an untimed pass over every scene first compiles any shape specialisation and asserts that each peer's
trajectories and ``disp`` are those of eager PyTorch within ``--peers-atol`` (metres; the max abs differences are
printed). Each peer's mean/p50/p99, the ratio peer / core and the fastest peer are printed and in ``--json``
(``peers``). Needs onnxruntime and onnx (onnxscript) for the export, and a C++ compiler for inductor:

    python tools/reference/bench.py --weights models/av1-history.safetensors --data $DATA/av1_val.tpcnd \\
        --tools target/release/tpcn-tools --blob models/default.tpcn --clock cpu --peers

``--scaling OUT.png`` instead runs the core alone at ``--tile`` 1, 2, 4 and 8 (``--blob`` may be given several
times: one curve per blob) and plots the mean latency against the mean points per scene (matplotlib):

    python tools/reference/bench.py --weights models/av1-agents.safetensors --data $DATA/synth_test.tpcnd \
        --tools target/release/tpcn-tools --blob a.tpcn --min-points 900 --max-points 1000 --limit 20 \
        --scaling docs/img/scaling.png
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import data as D  # noqa: E402
import model as M  # noqa: E402


def percentile(sorted_ms: list[float], q: float) -> float:
    """Nearest-rank percentile (as ``tpcn-tools bench``)."""
    n = len(sorted_ms)
    rank = min(max(int(np.ceil(q * n)), 1), n)
    return sorted_ms[rank - 1]


def summary(ms: list[float]) -> dict:
    s = sorted(ms)
    return {
        "p50_ms": percentile(s, 0.5),
        "p90_ms": percentile(s, 0.9),
        "p99_ms": percentile(s, 0.99),
        "max_ms": s[-1],
        "mean_ms": float(np.mean(s)),
    }


@torch.inference_mode()
def bench_reference(weights: str, dataset: str, warmup: int, passes: int, clock: str = "wall") -> dict:
    torch.set_num_threads(1)
    model = M.load_weights(weights, "cpu")
    crop = model.cfg["crop"]
    ds = D.Dataset(dataset)
    scenes = [ds.scene(i) for i in range(len(ds))]
    if not scenes:
        raise SystemExit(f"{dataset}: no scene")

    # cpu: this thread's CPU time (torch runs its one intra-op thread in the caller), as `tpcn-tools bench --clock cpu`
    now = time.thread_time if clock == "cpu" else time.perf_counter

    def forecast(sc):
        t0 = now()
        inp = M.preprocess(sc, crop)
        x = M.collate([inp])
        t1 = now()
        traj, disp = model(x)
        t2 = now()
        M.postprocess(traj.numpy(), disp.numpy(), inp)
        t3 = now()
        return (t3 - t0) * 1e3, (t2 - t1) * 1e3, len(inp.positions)

    for w in range(warmup):
        forecast(scenes[w % len(scenes)])
    total, fwd, pts = [], [], []
    start = time.perf_counter()
    for _ in range(passes):
        for sc in scenes:
            t, f, n = forecast(sc)
            total.append(t)
            fwd.append(f)
            pts.append(n)
    wall = time.perf_counter() - start
    out = summary(total)
    out.update({f"forward_{k}": v for k, v in summary(fwd).items()})
    out.update(
        {
            "scenes": len(scenes),
            "passes": passes,
            "scenes_per_s": len(total) / wall,
            "points_per_scene": float(np.mean(pts)),
            "torch": torch.__version__,
            "clock": clock,
            "threads": torch.get_num_threads(),
        }
    )
    return out


PEERS = ("eager", "compile", "compile_d3", "onnxruntime")


def bench_peers(weights: str, dataset: str, warmup: int, clock: str = "wall", atol: float = 1e-3) -> dict:
    """Eager PyTorch, dense-under-``torch.compile`` and dense-under-ONNX-Runtime on every scene of ``dataset``."""
    import shutil

    import onnxruntime as ort
    from torch._dynamo.utils import counters

    import peers as PE

    torch.set_num_threads(1)
    model = M.load_weights(weights, "cpu")
    crop = model.cfg["crop"]
    ds = D.Dataset(dataset)
    scenes = [ds.scene(i) for i in range(len(ds))]
    if not scenes:
        raise SystemExit(f"{dataset}: no scene")
    now = time.thread_time if clock == "cpu" else time.perf_counter
    info: dict = {"eager": {}, "compile": {}, "compile_d3": {}, "onnxruntime": {"ort": ort.__version__}}
    tmp = tempfile.mkdtemp(prefix="tpcn-onnx-")
    try:
        with torch.no_grad():  # (the exporter refuses inference tensors)
            x0 = M.collate([M.preprocess(scenes[0], crop)])
            ort_parts, i = PE.onnx_parts(model, x0, tmp)  # (the sessions hold the models in memory)
            info["onnxruntime"].update(i)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    comp_parts = PE.compiled_parts(PE.DenseParts(model))
    d3_parts = PE.compiled_parts(PE.DenseParts(model), only="d3")
    eager_split = PE.DenseParts(model)
    nets = {
        "eager": lambda x: model(x),
        "compile": lambda x: PE.run_split(model, comp_parts, x),
        "compile_d3": lambda x: PE.run_split(model, d3_parts, x),
        "onnxruntime": lambda x: PE.run_split(model, ort_parts, x),
    }
    with torch.inference_mode():
        t0 = time.perf_counter()
        nets["compile"](x0)
        info["compile"]["compile_s"] = time.perf_counter() - t0  # first call: dynamo + inductor, every graph
        t0 = time.perf_counter()
        nets["compile_d3"](x0)
        info["compile_d3"]["compile_s"] = time.perf_counter() - t0  # D3's graphs: already compiled (same code)
        # untimed check pass over every scene (also compiles any further shape specialisation)
        diff = {p: {"traj": 0.0, "disp": 0.0} for p in PEERS[1:]}
        t0 = time.perf_counter()
        for sc in scenes:
            x = M.collate([M.preprocess(sc, crop)])
            ref = nets["eager"](x)
            split = PE.run_split(model, eager_split, x)
            if not (torch.equal(ref[0], split[0]) and torch.equal(ref[1], split[1])):
                raise AssertionError("peers.run_split (eager) differs from TPCN.run")
            for p in PEERS[1:]:
                got = nets[p](x)
                diff[p]["traj"] = max(diff[p]["traj"], float((got[0] - ref[0]).abs().max()))
                diff[p]["disp"] = max(diff[p]["disp"], float((got[1] - ref[1]).abs().max()))
        info["compile"]["check_pass_s"] = time.perf_counter() - t0  # (all four peers)
        for p in PEERS[1:]:
            info[p]["max_abs_diff_traj_m"] = diff[p]["traj"]
            info[p]["max_abs_diff_disp"] = diff[p]["disp"]
            if not (diff[p]["traj"] <= atol and diff[p]["disp"] <= atol):
                raise AssertionError(f"{p}: outputs differ from eager PyTorch by {diff[p]} (> --peers-atol {atol})")
        graphs = int(counters["stats"]["unique_graphs"])

        def forecast(net, sc):
            t0 = now()
            inp = M.preprocess(sc, crop)
            x = M.collate([inp])
            t1 = now()
            traj, disp = net(x)
            t2 = now()
            M.postprocess(traj.numpy(), disp.numpy(), inp)
            t3 = now()
            return (t3 - t0) * 1e3, (t2 - t1) * 1e3

        for w in range(warmup):
            for p in PEERS:
                forecast(nets[p], scenes[w % len(scenes)])
        total = {p: [] for p in PEERS}
        fwd = {p: [] for p in PEERS}
        for k, sc in enumerate(scenes):
            for r in range(len(PEERS)):
                p = PEERS[(k + r) % len(PEERS)]
                t, f = forecast(nets[p], sc)
                total[p].append(t)
                fwd[p].append(f)
    info["compile"]["graphs"] = graphs
    info["compile"]["recompiles_while_timed"] = int(counters["stats"]["unique_graphs"]) - graphs
    out = {"scenes": len(scenes), "clock": clock, "threads": torch.get_num_threads(), "atol": atol}
    for p in PEERS:
        r = summary(total[p])
        r.update({f"forward_{k}": v for k, v in summary(fwd[p]).items()})
        r.update(info[p])
        out[p] = r
    out["fastest"] = min(PEERS, key=lambda p: out[p]["mean_ms"])
    return out


def core_bench(a, blob: str, tile: int, save: str | None = None) -> dict:
    """``tpcn-tools bench --json`` with the script's selection; ``save`` receives the scenes it timed."""
    cmd = [a.tools, "bench", "--model", blob, "--data", a.data, "--json", "--threads", "1"]
    cmd += ["--tile", str(tile), "--limit", str(a.limit), "--min-points", str(a.min_points)]
    cmd += ["--warmup", str(a.warmup), "--passes", str(a.passes), "--clock", a.clock]
    if a.max_points:
        cmd += ["--max-points", str(a.max_points)]
    if save:
        cmd += ["--save-scenes", save]
    run = subprocess.run(cmd, capture_output=True, text=True)
    if run.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)}: {run.stderr.strip()}")
    return json.loads(run.stdout)


def scaling(a) -> None:
    """Core latency at tile 1, 2, 4, 8 per blob; prints a table, writes the plot and ``OUT.json``."""
    if not (a.tools and a.blob):
        raise SystemExit("--scaling needs --tools and --blob")
    from plotting import pyplot

    plt = pyplot()

    curves = {}
    for blob in a.blob:
        rows = []
        for tile in (1, 2, 4, 8):
            r = core_bench(a, blob, tile)
            rows.append(r)
            print(
                f"{os.path.basename(blob)} ({r['precision']}) tile {tile}: {r['points_per_scene']:.0f} points, "
                f"mean {r['mean_ms']:.3f} ms, p50 {r['p50_ms']:.3f} ms, p99 {r['p99_ms']:.3f} ms, "
                f"{r['macs_per_scene'] / 1e6:.1f} MMAC"
            )
        base = rows[0]
        for r, tile in zip(rows, (1, 2, 4, 8)):
            r["latency_ratio"] = r["mean_ms"] / base["mean_ms"]
            r["points_ratio"] = r["points_per_scene"] / base["points_per_scene"]
        if len(rows) >= 3:
            print(
                f"  4x points ({rows[2]['points_ratio']:.2f}x): {rows[2]['latency_ratio']:.2f}x latency; "
                f"tile 2 -> 8 ({rows[3]['points_per_scene'] / rows[1]['points_per_scene']:.2f}x points): "
                f"{rows[3]['mean_ms'] / rows[1]['mean_ms']:.2f}x latency"
            )
        curves[f"{os.path.basename(blob)} ({base['precision']})"] = rows
    fig, ax = plt.subplots(figsize=(6.4, 4.2), dpi=110)
    for label, rows in curves.items():
        x = [r["points_per_scene"] for r in rows]
        y = [r["mean_ms"] for r in rows]
        ax.plot(x, y, "o-", label=label)
        ax.plot([0, x[-1]], [0, y[0] / x[0] * x[-1]], ":", color="grey", linewidth=1)
    ax.set_xlabel("points after the crop (mean per scene)")
    ax.set_ylabel("latency per scene, ms (mean, 1 thread)")
    ax.set_title(f"tpcn-tools bench --tile 1/2/4/8 on {os.path.basename(a.data)}")
    ax.set_xlim(left=0)
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, title="dotted: proportional to points", title_fontsize=7)
    fig.tight_layout()
    fig.savefig(a.scaling)
    with open(os.path.splitext(a.scaling)[0] + ".json", "w") as f:
        json.dump(curves, f, indent=1)
    print(f"wrote {a.scaling}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--weights", required=True, help="exported safetensors (the reference's weights)")
    ap.add_argument("--data", required=True, help="dataset file (.tpcnd)")
    ap.add_argument("--tools", help="tpcn-tools binary: benchmark the core too and print the ratio")
    ap.add_argument("--blob", action="append", help="model blob for the core (.tpcn), e.g. the int8 conversion")
    ap.add_argument("--scaling", help="plot the core's latency at tile 1, 2, 4, 8 into this PNG (core only)")
    ap.add_argument("--limit", type=int, default=0, help="first N scenes (after the point filter)")
    ap.add_argument("--tile", type=int, default=1, help="tpcn-tools bench --tile")
    ap.add_argument("--min-points", type=int, default=0)
    ap.add_argument("--max-points", type=int, default=0, help="0 = no upper bound")
    ap.add_argument("--warmup", type=int, default=20, help="untimed forecasts first (each side)")
    ap.add_argument("--passes", type=int, default=1, help="timed passes (the core's; the reference runs one)")
    ap.add_argument("--clock", choices=["wall", "cpu"], default="wall", help="latency clock, both sides (cpu: thread CPU time)")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument(
        "--peers", action="store_true",
        help="also time eager, dense-under-torch.compile and dense-under-ONNX-Runtime peers (see above)",
    )
    ap.add_argument(
        "--peers-atol", type=float, default=1e-3, help="largest allowed abs difference of a peer's outputs from eager's"
    )
    a = ap.parse_args()

    if a.scaling:
        scaling(a)
        return
    if a.blob and len(a.blob) > 1:
        raise SystemExit("one --blob per ratio run (several only with --scaling)")
    res = {"weights": a.weights, "data": a.data, "tile": a.tile}
    data = a.data
    with tempfile.TemporaryDirectory() as tmp:
        if a.tools:
            if not a.blob:
                raise SystemExit("--tools needs --blob")
            data = os.path.join(tmp, "scenes.tpcnd")
            res["core"] = core_bench(a, a.blob[0], a.tile, data)
        elif a.limit or a.tile != 1 or a.min_points or a.max_points:
            raise SystemExit("--limit, --tile and the point filter need --tools (the core selects the scenes)")
        res["reference"] = bench_reference(weights=a.weights, dataset=data, warmup=a.warmup, passes=1, clock=a.clock)
        if a.peers:
            res["peers"] = bench_peers(a.weights, data, a.warmup, a.clock, a.peers_atol)
    if "core" in res:
        c, r = res["core"], res["reference"]
        res["ratio_mean"] = r["mean_ms"] / c["mean_ms"]
        res["ratio_p50"] = r["p50_ms"] / c["p50_ms"]
        res["ratio_forward_mean"] = r["forward_mean_ms"] / c["mean_ms"]
        if "peers" in res:
            for p in PEERS:
                v = res["peers"][p]
                v["ratio_mean"] = v["mean_ms"] / c["mean_ms"]
                v["ratio_p50"] = v["p50_ms"] / c["p50_ms"]
                v["ratio_p99"] = v["p99_ms"] / c["p99_ms"]
    if a.json:
        print(json.dumps(res))
        return
    r = res["reference"]
    print(f"scenes {r['scenes']} from {a.data} (tile {a.tile}), {r['points_per_scene']:.1f} points per scene")
    print(f"{'':<24} {'p50 ms':>9} {'p90 ms':>9} {'p99 ms':>9} {'max ms':>9} {'mean ms':>9}")
    rows = [("reference (whole)", r), ("reference (network)", {k[8:]: v for k, v in r.items() if k.startswith("forward_")})]
    if "peers" in res:
        for p in PEERS:
            v = res["peers"][p]
            rows.append((f"peer {p}", v))
            rows.append((f"peer {p} (network)", {k[8:]: x for k, x in v.items() if k.startswith("forward_")}))
    if "core" in res:
        rows.append((f"core ({res['core']['precision']})", res["core"]))
    for name, v in rows:
        print(f"{name:<24} " + " ".join(f"{v[k]:>9.3f}" for k in ["p50_ms", "p90_ms", "p99_ms", "max_ms", "mean_ms"]))
    if "core" in res:
        print(
            f"ratio reference / core: mean {res['ratio_mean']:.1f}x, p50 {res['ratio_p50']:.1f}x "
            f"(network alone vs the whole core forecast: {res['ratio_forward_mean']:.1f}x)"
        )
    if "peers" in res:
        pr = res["peers"]
        print(
            f"peers, interleaved scene by scene ({pr['scenes']} scenes, {pr['clock']} clock): torch.compile "
            f"{pr['compile']['compile_s']:.1f} s to compile ({pr['compile']['graphs']} graphs, "
            f"{pr['compile']['recompiles_while_timed']} recompiled while timed), ONNX export "
            f"{pr['onnxruntime']['export_s']:.1f} s (onnxruntime {pr['onnxruntime']['ort']})"
        )
        for p in PEERS[1:]:
            print(
                f"  {p} vs eager, max abs diff: traj {pr[p]['max_abs_diff_traj_m']:.3g} m, "
                f"disp {pr[p]['max_abs_diff_disp']:.3g} (asserted <= {pr['atol']:g})"
            )
        for p in PEERS:
            v = pr[p]
            line = f"  {p:<12} mean {v['mean_ms']:.3f} ms, p50 {v['p50_ms']:.3f} ms, p99 {v['p99_ms']:.3f} ms"
            if "ratio_mean" in v:
                line += (
                    f"; {p} / core: mean {v['ratio_mean']:.2f}x, p50 {v['ratio_p50']:.2f}x, "
                    f"p99 {v['ratio_p99']:.2f}x"
                )
            print(line)
        print(f"  fastest peer: {pr['fastest']}")


if __name__ == "__main__":
    main()
