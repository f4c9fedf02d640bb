#!/usr/bin/env python3
"""Compare a target's firmware/checker report with the host's (docs/EMBEDDED.md, "Checks").

Usage: compare.py HOST.txt TARGET.txt [--exact | --tolerance] [--golden DIR]

Both reports must end with `done ok`. The counters of every scene (points, cropped, instances, agents, voxels),
the rejected scenes and the capacity scene's counters must be equal. Then:
  --exact      (int8) every `scene`/`total`/`capacity` hash equal: bit-identical outputs;
  --tolerance  (f32, the default) every `val` value (disp and local trajectory, f32) within 1e-3 absolute or
               1e-4 relative (docs/MODEL.md's tolerance); identical hashes are reported as bit-identical.
  --golden DIR also match every forecast scene's `golden` line (agents, hash, best endpoint bits) with the line
               of its fixture scene in DIR/<fixture>.txt (tests/golden/int8, written by tools/tests/int8_engine.rs);
               scenes.txt beside this script says which fixture scene each dumped scene is.
Exit status 0 when the reports agree, 1 otherwise (the first differences are printed).
"""
import os
import re
import struct
import sys

ABS, REL = 1e-3, 1e-4


def parse(path):
    lines = open(path, encoding="utf-8", errors="replace").read().splitlines()
    if not any(line.startswith("done ok") for line in lines):
        sys.exit(f"{path}: no `done ok` line (the run failed or was cut short)")
    counters, hashes, vals, golden = {}, {}, {}, {}
    for line in lines:
        w = line.split()
        if line.startswith("golden "):
            golden[int(w[1])] = w[2:]
        elif line.startswith("scene ") and " rejected" in line:
            counters[("scene", w[1])] = "rejected"
        elif line.startswith("scene "):
            counters[("scene", w[1])] = " ".join(w[2:-2])
            hashes[("scene", w[1])] = w[-1]
        elif line.startswith("total "):
            counters[("total",)] = " ".join(w[1:-2])
            hashes[("total",)] = w[-1]
        elif line.startswith("capacity "):
            m = re.match(r"capacity (.*) hash (\w+) stack \d+$", line)
            if not m:
                sys.exit(f"{path}: bad capacity line: {line}")
            counters[("capacity",)] = m.group(1)
            hashes[("capacity",)] = m.group(2)
        elif line.startswith("val "):
            vals[tuple(w[1:4])] = [struct.unpack("<f", bytes.fromhex(h)[::-1])[0] for h in w[4:]]
    return counters, hashes, vals, golden


def check_golden(report, golden_dir, errors):
    """Match the report's `golden` lines with the golden files; returns the number matched."""
    here = os.path.dirname(os.path.abspath(__file__))
    matched = 0
    for line in open(os.path.join(here, "scenes.txt")):
        k, fixture, index = line.split()
        k = int(k)
        if k not in report[3]:
            continue  # rejected by this configuration
        stem = os.path.basename(fixture).rsplit(".", 1)[0]
        path = os.path.join(golden_dir, stem + ".txt")
        if not os.path.exists(path):
            errors.append(f"golden: {path} missing (dump scene {k})")
            continue
        want = [g.split() for g in open(path) if g.split() and g.split()[0] == index]
        if not want:
            errors.append(f"golden: {path} has no scene {index}")
            continue
        got = report[3][k]
        if want[0][2:] != got:
            errors.append(f"golden: dump scene {k} = {stem} {index}: want {want[0][2:]} got {got}")
        else:
            matched += 1
    return matched


def main():
    argv = sys.argv[1:]
    golden_dir = None
    if "--golden" in argv:
        i = argv.index("--golden")
        golden_dir = argv[i + 1]
        del argv[i : i + 2]
    args = [a for a in argv if not a.startswith("--")]
    exact = "--exact" in argv
    if len(args) != 2:
        sys.exit(__doc__)
    host, target = parse(args[0]), parse(args[1])
    errors = []
    if host[0] != target[0]:
        for k in sorted(set(host[0]) | set(target[0])):
            if host[0].get(k) != target[0].get(k):
                errors.append(f"counters {k}: host {host[0].get(k)!r} target {target[0].get(k)!r}")
    same_hash = host[1] == target[1] and host[2] == target[2]
    worst = 0.0
    if exact and not same_hash:
        if host[2] != target[2]:
            errors.append("val lines differ")
        for k in sorted(set(host[1]) | set(target[1])):
            if host[1].get(k) != target[1].get(k):
                errors.append(f"hash {k}: host {host[1].get(k)} target {target[1].get(k)}")
    if not exact:
        if set(host[2]) != set(target[2]):
            errors.append(f"val lines differ: host {len(host[2])} target {len(target[2])}")
        for k in sorted(set(host[2]) & set(target[2])):
            a, b = host[2][k], target[2][k]
            if len(a) != len(b):
                errors.append(f"val {k}: {len(a)} vs {len(b)} values")
                continue
            for i, (x, y) in enumerate(zip(a, b)):
                d = abs(x - y)
                worst = max(worst, d)
                if not d <= max(ABS, REL * abs(x)):
                    errors.append(f"val {k}[{i}]: host {x} target {y}")
    matched = check_golden(target, golden_dir, errors) if golden_dir else 0
    if golden_dir and matched == 0:
        errors.append("golden: no scene matched")
    for e in errors[:20]:
        print("MISMATCH", e)
    if errors:
        print(f"compare {args[1]}: FAILED ({len(errors)} differences)")
        return 1
    n = len(host[2])
    how = "bit-identical (all hashes and values equal)" if same_hash else f"within tolerance (max |diff| {worst:.3g})"
    gold = f"; {matched} scenes equal to the golden files" if golden_dir else ""
    print(f"compare {args[1]}: {how}; {n} agent-modes, {len(host[0])} counter lines{gold}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
