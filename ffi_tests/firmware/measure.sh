#!/usr/bin/env bash
# Builds the firmware and the hosted checker for every target and configuration, runs each in emulation, compares
# every report with the host's, and prints the size/stack table of docs/EMBEDDED.md.
#
# Usage: ffi_tests/firmware/measure.sh MODEL.tpcn [--exact] [--golden DIR] [--float] [--only TARGET,...]
#                                     [--config default|small]
#   MODEL       the model blob linked into the firmware and read by the checker
#   --exact     the outputs must be bit-identical to the host's (else: docs/MODEL.md's f32 tolerance)
#   --golden D  also match the golden int8 outputs in D (tests/golden/int8)
#   --float     use tpcn::Engine (f32 buffers; f32/f16 models) instead of tpcn::Int8Engine (int8 models)
# Logs and the table go to $TPCN_FW_OUT (default /tmp/tpcn-firmware). Needs: the rustup targets below,
# qemu-system-arm, qemu-system-aarch64 (package qemu-system-arm), qemu-system-riscv32 (qemu-system-misc),
# qemu-aarch64 (qemu-user), gcc-aarch64-linux-gnu + libc6-dev-arm64-cross, readelf, python3.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
model="$(realpath "$1")"
shift
mode=--tolerance only="" configs="default small" golden=() engine=int8 float=""
while [ $# -gt 0 ]; do
  case "$1" in
    --exact) mode=--exact ;;
    --golden) golden=(--golden "$(realpath "$2")"); shift ;;
    --float) engine=float float=",float" ;;
    --only) only="$2"; shift ;;
    --config) configs="$2"; shift ;;
    *) echo "unknown argument $1" >&2; exit 2 ;;
  esac
  shift
done
out="${TPCN_FW_OUT:-/tmp/tpcn-firmware}"
mkdir -p "$out"
export TPCN_FW_MODEL="$model" CARGO_TERM_COLOR=never
# Its own target folder under the repository's (ignored) target/, so it never waits on the workspace's lock.
tdir="$here/../../target/firmware"
cd "$here"

# target | runner (the ELF is appended) | machine
targets=(
  "thumbv7em-none-eabihf|qemu-system-arm -M mps2-an386 -nographic -semihosting-config enable=on,target=native -kernel|mps2-an386 Cortex-M4F"
  "thumbv8m.main-none-eabihf|qemu-system-arm -M mps2-an505 -nographic -semihosting-config enable=on,target=native -kernel|mps2-an505 Cortex-M33"
  "aarch64-unknown-none|qemu-system-aarch64 -M virt -cpu cortex-a53 -nographic -net none -semihosting-config enable=on,target=native -kernel|virt Cortex-A53"
  "riscv32imac-unknown-none-elf|qemu-system-riscv32 -M virt -bios none -nographic -net none -semihosting-config enable=on,target=native -kernel|virt RV32IMAC"
  "aarch64-unknown-linux-gnu|qemu-aarch64 -L /usr/aarch64-linux-gnu|qemu-aarch64 (Linux)"
)

build() { # target features bin
  nice -n 10 cargo build -q --release --target-dir "$tdir" --target "$1" --features "$2" --bin "$3"
}

status=0
rows="$out/rows.txt"
: >"$rows"
for cfg in $configs; do
  extra="$float"
  [ "$cfg" = small ] && extra="$extra,small"
  name="$engine-$cfg"
  host="$out/host-$name.txt"
  build x86_64-unknown-linux-gnu "std$extra" check
  "$tdir/x86_64-unknown-linux-gnu/release/check" "$model" scenes.bin >"$host"
  echo "host ($name): $(grep '^done' "$host")"
  for entry in "${targets[@]}"; do
    IFS='|' read -r target runner machine <<<"$entry"
    [ -n "$only" ] && [[ ",$only," != *",$target,"* ]] && continue
    log="$out/$target-$name.txt"
    start=$SECONDS
    if [ "$target" = aarch64-unknown-linux-gnu ]; then
      build "$target" "std$extra" check
      elf="$tdir/$target/release/check"
      # shellcheck disable=SC2086
      timeout 300 $runner "$elf" "$model" scenes.bin >"$log" 2>&1 || true
    else
      build "$target" "rt$extra" firmware
      elf="$tdir/$target/release/firmware"
      # shellcheck disable=SC2086
      timeout 300 $runner "$elf" >"$log" 2>&1 || true
    fi
    if python3 compare.py "$host" "$log" $mode "${golden[@]}"; then
      result=pass
    else
      result=FAIL
      status=1
      grep -v '^val' "$log" | tail -5
    fi
    python3 - "$elf" "$log" "$target" "$name" "$machine" "$result" "$((SECONDS - start))" >>"$rows" <<'PY'
import re, subprocess, sys
elf, log, target, cfg, machine, result, secs = sys.argv[1:]
sec = {}
for line in subprocess.run(["readelf", "-SW", elf], capture_output=True, text=True, check=True).stdout.splitlines():
    m = re.match(r"\s*\[\s*\d+\]\s+(\S+)\s+\S+\s+[0-9a-f]+\s+[0-9a-f]+\s+([0-9a-f]+)", line)
    if m:
        sec[m.group(1)] = sec.get(m.group(1), 0) + int(m.group(2), 16)
g = lambda *names: sum(sec.get(n, 0) for n in names)
text = g(".text", ".vector_table", ".ARM.exidx", ".init", ".fini", ".plt")
rodata = g(".rodata", ".eh_frame", ".eh_frame_hdr", ".gcc_except_table", ".data.rel.ro")
model, ram = g(".model"), g(".data", ".bss", ".sdata", ".sbss", ".tbss", ".tdata")
report = open(log, errors="replace").read()
stack = re.search(r"^stack_peak (\d+)", report, re.M)
eng = re.search(r"engine_bytes (\d+)", report)
f = lambda v: f"{v:,}"
mtxt = f(model) if model else "file"
rtxt = f(rodata + model) if model else "file"
print(f"| `{target}` | {cfg} | {machine} | {f(text)} | {f(rodata)} | {rtxt} | {f(ram)} | {f(int(eng.group(1))) if eng else '?'} "
      f"| {f(int(stack.group(1))) if stack else '?'} | {result} ({secs} s) |")
PY
    tail -1 "$rows"
  done
done

table="$out/table.md"
{
  echo "| target | config | emulated on | code (.text) | rodata, model excluded | rodata + model | static RAM (.data + .bss) | engine | peak stack of predict | check |"
  echo "|---|---|---|---|---|---|---|---|---|---|"
  cat "$rows"
} >"$table"
echo
cat "$table"
exit $status
