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
Where both reports have the C API view's lines (`api`, `wval`, below; the Rust firmware and checker print them),
those are compared too, as the `val` lines are. A report with a `view capi` line (the C firmware, ffi_tests/firmware_c/) holds only what the C API returns: its
`scene`, `total` and `capacity` lines have no hash and it has no `val` and `golden` lines (the C API returns no local
trajectories and mode order). Then the counters are compared as above, and instead of the hashes and `val` lines the
`api` hashes (counters, per agent track, instance, modes, `disp`, `prob` and world trajectories) and the `wval` lines
(`disp`, `prob` as f32 bits, world trajectories as f64 bits): equal with --exact, within the tolerance otherwise;
--golden then checks the host report's `golden` lines (the C report equals the host's in everything the C API
returns, and the host's forecasts equal the golden ones).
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
    counters, hashes, vals, golden, api, wvals = {}, {}, {}, {}, {}, {}
    capi = "view capi" in lines
    for line in lines:
        w = line.split()
        if line.startswith("golden "):
            golden[int(w[1])] = w[2:]
        elif line.startswith("scene ") and " rejected" in line:
            counters[("scene", w[1])] = "rejected"
        elif line.startswith("scene "):
            m = re.match(r"scene (\d+) (.*?)(?: hash (\w+))?$", line)
            counters[("scene", m.group(1))] = m.group(2)
            hashes[("scene", m.group(1))] = m.group(3)
        elif line.startswith("total "):
            m = re.match(r"total (.*?)(?: hash (\w+))?$", line)
            counters[("total",)] = m.group(1)
            hashes[("total",)] = m.group(2)
        elif line.startswith("capacity "):
            m = re.match(r"capacity (.*?)(?: hash (\w+))? stack \d+$", line)
            if not m:
                sys.exit(f"{path}: bad capacity line: {line}")
            counters[("capacity",)] = m.group(1)
            hashes[("capacity",)] = m.group(2)
        elif line.startswith("val "):
            vals[tuple(w[1:4])] = [struct.unpack("<f", bytes.fromhex(h)[::-1])[0] for h in w[4:]]
        elif line.startswith("api "):
            api[tuple(w[1:-1])] = w[-1]
        elif line.startswith("wval "):
            f32 = [struct.unpack("<f", bytes.fromhex(h)[::-1])[0] for h in w[4:6]]
            wvals[tuple(w[1:4])] = f32 + [struct.unpack("<d", bytes.fromhex(h)[::-1])[0] for h in w[6:]]
    return counters, hashes, vals, golden, api, wvals, capi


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
    capi = host[6] or target[6]
    # what is compared besides the counters: the whole report's hashes and values and, where both have them, the
    # C API view's `api` hashes and `wval` lines; only the latter for a C API view
    kinds = [(4, 5)] if capi else [(1, 2)] + ([(4, 5)] if host[5] and target[5] else [])
    errors = []
    if host[0] != target[0]:
        for k in sorted(set(host[0]) | set(target[0])):
            if host[0].get(k) != target[0].get(k):
                errors.append(f"counters {k}: host {host[0].get(k)!r} target {target[0].get(k)!r}")
    if capi and not host[5]:
        errors.append(f"{args[0]}: no wval lines to compare the C API view with")
    same_hash = all(host[hk] == target[hk] and host[vk] == target[vk] for hk, vk in kinds)
    worst = 0.0
    for hk, vk in kinds:
        name = "wval" if vk == 5 else "val"
        if exact and not same_hash:
            if host[vk] != target[vk]:
                diff = [k for k in sorted(set(host[vk]) | set(target[vk])) if host[vk].get(k) != target[vk].get(k)]
                errors.append(f"{name} lines differ ({len(diff)}; scene, agent, mode of the first: {diff[:3]})")
            for k in sorted(set(host[hk]) | set(target[hk])):
                if host[hk].get(k) != target[hk].get(k):
                    errors.append(f"hash {k}: host {host[hk].get(k)} target {target[hk].get(k)}")
        if not exact:
            if set(host[vk]) != set(target[vk]):
                errors.append(f"{name} lines differ: host {len(host[vk])} target {len(target[vk])}")
            for k in sorted(set(host[vk]) & set(target[vk])):
                a, b = host[vk][k], target[vk][k]
                if len(a) != len(b):
                    errors.append(f"{name} {k}: {len(a)} vs {len(b)} values")
                    continue
                for i, (x, y) in enumerate(zip(a, b)):
                    d = abs(x - y)
                    worst = max(worst, d)
                    if not d <= max(ABS, REL * abs(x)):
                        errors.append(f"{name} {k}[{i}]: host {x} target {y}")
    # the C API view has no golden lines: the host's are checked (the target equals the host in what it returns)
    matched = check_golden(host if capi else target, golden_dir, errors) if golden_dir else 0
    if golden_dir and matched == 0:
        errors.append("golden: no scene matched")
    for e in errors[:20]:
        print("MISMATCH", e)
    if errors:
        print(f"compare {args[1]}: FAILED ({len(errors)} differences)")
        return 1
    n = len(host[5] if capi else host[2])
    what = "C API view: api hashes and wval" if capi else "all hashes and"
    how = f"bit-identical ({what} values equal)" if same_hash else f"within tolerance (max |diff| {worst:.3g})"
    gold = f"; {matched} scenes equal to the golden files{' (host report)' if capi else ''}" if golden_dir else ""
    print(f"compare {args[1]}: {how}; {n} agent-modes, {len(host[0])} counter lines{gold}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
