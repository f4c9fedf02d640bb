#!/usr/bin/env bash
# Counts the guest instructions each forecast retires under QEMU (docs/EMBEDDED.md, "Retired instructions per
# scene (QEMU)"): builds the int8 firmware of ffi_tests/firmware (and the aarch64 Linux checker) as measure.sh
# does, runs each under QEMU with the counting plugin of insn.c, and prints one table row per target.
#
# Usage: ffi_tests/qemu_insn/count.sh MODEL.tpcn [--config small|default] [--only TARGET,...] [--profile N]
#                                     [--cpu-a64 CPU]
#   --config     the engine capacities (default: small, the microcontroller ones; measure.sh's --config)
#   --only       a comma-separated subset of the targets below
#   --profile N  also print, per target, the N functions that retire the most instructions over the whole run
#                (exclusive: each function's own instructions, from a per-block profile mapped to symbols)
#   --cpu-a64    the CPU QEMU emulates for the two aarch64 targets (default cortex-a53 for the bare-metal one, QEMU's
#                default for qemu-aarch64); e.g. `max` for a dotprod CPU
#
# Per scene: the plugin marks every entry of the engine's `predict_with` and every return from it (the instruction
# after each call; where a function only tail-calls it, after each call of that function, up to three levels up);
# a scene's count is the instructions from the entry to the return, the whole forecast and
# nothing else (not the start-up, the model check, the scene's reading or the report). Where the call is a tail
# call (no return address in the caller), the count runs to the next entry or to the exit, and the row says
# `period`. Logs go to $TPCN_INSN_OUT (default /tmp/tpcn-insn). Needs what measure.sh needs, a C compiler and
# llvm-objdump (or binutils' objdump for each target: binutils-arm-none-eabi, binutils-aarch64-linux-gnu; or the
# one $TPCN_OBJDUMP names).
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$(cd "$here/../.." && pwd)"
model="$(realpath "$1")"
shift
cfg=small only="" profile=0 cpu64=""
while [ $# -gt 0 ]; do
  case "$1" in
    --config) cfg="$2"; shift ;;
    --only) only="$2"; shift ;;
    --profile) profile="$2"; shift ;;
    --cpu-a64) cpu64="$2"; shift ;;
    *) echo "unknown argument $1" >&2; exit 2 ;;
  esac
  shift
done
out="${TPCN_INSN_OUT:-/tmp/tpcn-insn}"
mkdir -p "$out"
export TPCN_FW_MODEL="$model" CARGO_TERM_COLOR=never
# measure.sh's target folder, so the same builds serve both scripts ($TPCN_FW_TARGET_DIR: another one, e.g. for a
# build with other RUSTFLAGS such as CARGO_TARGET_AARCH64_UNKNOWN_NONE_RUSTFLAGS="-C target-feature=+dotprod")
tdir="$(realpath -m "${TPCN_FW_TARGET_DIR:-$root/target/firmware}")"
plugin="$root/target/qemu_insn/libinsn.so"
mkdir -p "$(dirname "$plugin")"
cc -O2 -Wall -Wextra -shared -fPIC -o "$plugin" "$here/insn.c"
features=rt
[ "$cfg" = small ] && features=rt,small

a53="${cpu64:-cortex-a53}"
a64user=()
[ -n "$cpu64" ] && a64user=(-cpu "$cpu64")
# target | runner (the plugin options, then the ELF are appended)
targets=(
  "thumbv7em-none-eabihf|qemu-system-arm -M mps2-an386 -nographic -semihosting-config enable=on,target=native"
  "thumbv8m.main-none-eabihf|qemu-system-arm -M mps2-an505 -nographic -semihosting-config enable=on,target=native"
  "aarch64-unknown-none|qemu-system-aarch64 -M virt -cpu $a53 -nographic -net none -semihosting-config enable=on,target=native"
  "aarch64-unknown-linux-gnu|qemu-aarch64 ${a64user[*]} -L /usr/aarch64-linux-gnu"
)

objdump_for() {
  if [ -n "${TPCN_OBJDUMP:-}" ]; then echo "$TPCN_OBJDUMP"
  elif command -v llvm-objdump >/dev/null; then echo llvm-objdump
  elif [ "${1%%-*}" = aarch64 ]; then echo aarch64-linux-gnu-objdump
  else echo arm-none-eabi-objdump; fi
}

cd "$root/ffi_tests/firmware"
rows="$out/rows-$cfg.md"
: >"$rows"
for entry in "${targets[@]}"; do
  IFS='|' read -r target runner <<<"$entry"
  [ -n "$only" ] && [[ ",$only," != *",$target,"* ]] && continue
  log="$out/$target-int8-$cfg"
  if [ "$target" = aarch64-unknown-linux-gnu ]; then
    nice -n 10 cargo build -q --release --target-dir "$tdir" --target "$target" --features "std${features#rt}" --bin check
    elf="$tdir/$target/release/check"
    # a PIE: QEMU loads it at a fixed base, which `-d page` prints (start_code)
    base=$($runner -d page "$elf" 2>&1 | awk '/^start_code/ {print $2; exit}' || true)
    args=("$elf" "$model" scenes.bin)
  else
    nice -n 10 cargo build -q --release --target-dir "$tdir" --target "$target" --features "$features" --bin firmware
    elf="$tdir/$target/release/firmware"
    base=0
    args=(-kernel "$elf")
  fi
  # the marks: predict_with's entry and the instruction after each call of it
  marks=$(python3 - "$(objdump_for "$target")" "$elf" "$base" <<'PY'
import re, subprocess, sys
objdump, elf, base = sys.argv[1], sys.argv[2], int(sys.argv[3], 0)
sym = [l.split() for l in subprocess.run(["nm", elf], capture_output=True, text=True, check=True).stdout.splitlines()]
fn = [s for s in sym if len(s) == 3 and "12predict_with" in s[2] and "Engine" in s[2]]
if len(fn) != 1:
    sys.exit(f"expected one predict_with symbol in {elf}, found {len(fn)}")
entry, name = int(fn[0][0], 16) & ~1, fn[0][2]
dis = subprocess.run([objdump, "-d", "--no-show-raw-insn", elf], capture_output=True, text=True, check=True).stdout
insn = re.compile(r"^\s*([0-9a-f]+):\s+(\S+)\s*(.*)$")
head = re.compile(r"^([0-9a-f]+) <(.*)>:$")
lines, owner, cur = [], [], None
for l in dis.splitlines():
    h = head.match(l)
    if h:
        cur = h.group(2)
    m = insn.match(l)
    if m:
        lines.append(m)
        owner.append(cur)
# the instruction after each call of predict_with; where a function tail-calls it (`b`), the instruction after each
# call of that function instead (a closure that only forwards, say), up to three levels up
rets, callees, seen = [], {name}, set()
for _ in range(3):
    tails = set()
    for k, (a, b) in enumerate(zip(lines, lines[1:])):
        op, target = a.group(2), re.search(r"<([^>+]*)>", a.group(3))
        if not target or target.group(1) not in callees:
            continue
        if op in ("bl", "blx"):
            rets.append(int(b.group(1), 16))
        elif op in ("b", "b.w") and owner[k] not in callees and owner[k] not in seen:
            tails.add(owner[k])
    seen |= callees
    callees = tails
    if not tails:
        break
print(" ".join(f"mark={base + v:#x}" for v in [entry] + rets), f"entry={base + entry:#x}")
PY
)
  entry_mark="${marks##*entry=}"
  marks="${marks% entry=*}"
  popt="$plugin,${marks// /,}"
  [ "$profile" != 0 ] && popt="$popt,profile=on"
  # shellcheck disable=SC2086
  timeout 600 $runner -d plugin -D "$log.insn" -plugin "$popt" "${args[@]}" >"$log.txt" 2>&1 || true
  grep -q '^done ok' "$log.txt" || { echo "$target: the run failed (see $log.txt)" >&2; exit 1; }
  python3 - "$log.txt" "$log.insn" "$entry_mark" "$target" "$cfg" "$out/header.md" "$profile" "$elf" "$base" "$rows" <<'PY'
import re, subprocess, sys
report, insn, entry, target, cfg, header, profile, elf, base, rows = sys.argv[1:]
entry, profile, base = int(entry, 16), int(profile), int(base, 0)
events, total, tbs = [], 0, []
for line in open(insn):
    f = line.split()
    if f[:2] == ["insn", "mark"]:
        events.append((int(f[2], 16), int(f[3])))
    elif f[:2] == ["insn", "total"]:
        total = int(f[2])
    elif f[:2] == ["insn", "tb"]:
        tbs.append((int(f[2], 16), int(f[3]), int(f[4])))
# the forecasts in order: the dump's scenes that reached predict (a scene-capacity rejection never calls it), then
# the capacity-filled scene
names = []
for line in open(report, errors="replace"):
    m = re.match(r"^scene (\d+) (points|rejected: (.*))", line)
    if m and not (m.group(3) or "").startswith("scene capacity"):
        names.append(f"scene {m.group(1)}" + (" (rejected by the engine)" if m.group(3) else ""))
names.append("capacity scene")
calls, i = [], 0
while i < len(events):
    a, c = events[i]
    if a != entry:
        i += 1
        continue
    if i + 1 < len(events) and events[i + 1][0] != entry:
        calls.append((c, events[i + 1][1], "")); i += 2
    else:
        end = events[i + 1][1] if i + 1 < len(events) else total
        calls.append((c, end, " (period)")); i += 1
if len(calls) != len(names):
    sys.exit(f"{target}: {len(calls)} predict calls, {len(names)} forecasts in the report")
f = lambda v: f"{v:,}"
startup = calls[0][0] if calls else total
cells = [f(b - a) + p for (a, b, p) in calls]
with open(header, "w") as h:
    h.write(f"| target | config | {' | '.join(names)} | the dump's scenes | start-up (before the first forecast) "
            "| whole run |\n")
    h.write("|---" * (len(names) + 5) + "|\n")
dump = sum(b - a for n, (a, b, p) in zip(names, calls) if n != "capacity scene")
row = f"| `{target}` | int8-{cfg} | {' | '.join(cells)} | {f(dump)} | {f(startup)} | {f(total)} |"
print(row)
with open(rows, "a") as r:
    r.write(row + "\n")
if profile and tbs:
    # exclusive instructions per function, inside the forecasts only where every call is a clean window: the blocks
    # are counted over the whole run, so the start-up's functions appear too (the model check, the report)
    syms = []
    for l in subprocess.run(["nm", "-C", "-n", elf], capture_output=True, text=True, check=True).stdout.splitlines():
        p = l.split(maxsplit=2)
        if len(p) == 3 and p[1] in "tTwW" and not p[2].startswith("$"):
            syms.append((base + (int(p[0], 16) & ~1), p[2]))
    import bisect
    # the ELF's own code: its symbols up to the end of its last executable section (a hosted run also executes
    # ld.so and libc, mapped elsewhere: "outside the ELF")
    hdr = subprocess.run(["readelf", "-SW", elf], capture_output=True, text=True, check=True).stdout
    ends = [int(m.group(1), 16) + int(m.group(2), 16)
            for m in re.finditer(r"\s\S+\s+PROGBITS\s+([0-9a-f]+)\s+[0-9a-f]+\s+([0-9a-f]+)\s+\S+\s+\S*X", hdr)]
    hi = base + max(ends) if ends else None
    addrs = [a for a, _ in syms]
    per_fn = {}
    for va, n, ex in tbs:
        k = bisect.bisect_right(addrs, va) - 1
        name = syms[k][1] if k >= 0 and (hi is None or va < hi) else "(outside the ELF)"
        per_fn[name] = per_fn.get(name, 0) + n * ex
    whole = sum(per_fn.values())
    for name, v in sorted(per_fn.items(), key=lambda kv: -kv[1])[:profile]:
        print(f"    {100 * v / whole:5.1f}%  {f(v)}  {name[:150]}")
PY
done
echo
cat "$out/header.md" "$rows"
