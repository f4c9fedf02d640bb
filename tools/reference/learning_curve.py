#!/usr/bin/env python3
"""The learning curve of docs/ACCURACY.md (issue 12): validation minFDE6 and minFDE1 against the share of the
AV1 training split, from the ``eval.json`` files that ``ablations.sh`` writes (runs ``lc25``, ``lc50``, ``full``:
25 / 50 / 100 % of the 2,500 sequences, the same number of optimiser steps), with the constant-velocity and
history-only MLP baselines as horizontal lines (their values from an ``evaluate.py`` / ``mlp_baseline.py`` JSON, or
given on the command line).

    python tools/reference/learning_curve.py --runs $RUNS/abl --mlp $RUNS/mlp/result.json \
        --out docs/img/learning_curve.png
"""

from __future__ import annotations

import argparse
import json
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from plotting import pyplot  # noqa: E402

RUNS = [("lc25", 25), ("lc50", 50), ("full", 100)]


def load(path: str) -> dict:
    with open(path) as f:
        return json.load(f)


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--runs", required=True, help="the ablations.sh run directory")
    p.add_argument("--mlp", help="the MLP baseline's metrics JSON (mlp_baseline.py result.json: its 'val' object)")
    p.add_argument("--extra", action="append", default=[], metavar="LABEL=EVAL_JSON",
                   help="another model's evaluate.py JSON, drawn as a horizontal line (e.g. the committed model)")
    p.add_argument("--out", required=True, help="PNG to write")
    a = p.parse_args(argv)

    xs, fde6, fde1 = [], [], []
    cv = None
    for name, pct in RUNS:
        r = load(os.path.join(a.runs, name, "eval.json"))
        xs.append(pct)
        fde6.append(r["model"]["minFDE6"])
        fde1.append(r["model"]["minFDE1"])
        cv = r.get("cv", cv)
    lines = []
    if cv:
        lines.append(("constant velocity", cv, ":"))
    if a.mlp:
        m = load(a.mlp)
        lines.append(("history-only MLP", m.get("val", m.get("model", m)), "--"))
    for e in a.extra:
        label, path = e.split("=", 1)
        lines.append((label, load(path)["model"], "-."))

    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for ax, key, ys in ((axes[0], "minFDE6", fde6), (axes[1], "minFDE1", fde1)):
        ax.plot(xs, ys, "o-", color="tab:red", label="TPCN, width 32, 1,250 steps")
        for label, vals, style in lines:
            if key in vals:
                ax.axhline(vals[key], linestyle=style, color="grey", label=label)
        ax.set_xlabel("share of the 2,500 AV1 training sequences (%)")
        ax.set_ylabel(f"validation {key} (m)")
        ax.set_xticks(xs)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle("Learning curve at a fixed number of optimiser steps (AV1 validation, 500 targets)")
    fig.tight_layout()
    fig.savefig(a.out, dpi=110)
    for x, y6, y1 in zip(xs, fde6, fde1):
        print(f"{x:3d} %  minFDE6 {y6:.3f}  minFDE1 {y1:.3f}")
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
