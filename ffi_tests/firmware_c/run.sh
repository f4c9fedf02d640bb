#!/usr/bin/env bash
# Builds the C firmware (docs/EMBEDDED.md, "The C firmware") against include/tpcn.h and the thumbv7em libtpcn.a,
# runs it in QEMU mps2-an386 (Cortex-M4F), compares its report with the hosted Rust checker's (the same engine
# capacities, on the x86_64 host) and with the golden int8 outputs, and prints its flash, RAM and stack.
#
# Usage: ffi_tests/firmware_c/run.sh [MODEL.tpcn] [--any]     (default: models/default-a8.tpcn, the 8-bit int8 model)
#   default  the small int8 engine (TPCN_ENGINE_INT8_SMALL) in the memory of a Cortex-M4F microcontroller with
#            2 MiB of flash and 640 KiB of SRAM (mps2-an386-640k.ld; the link fails if it does not fit)
#   --any    the all-precision engine (tpcn_engine_init, 16 MB) in the board's 16 MiB PSRAM
#            (ffi_tests/firmware/link/mps2-an386.ld)
# Needs: arm-none-eabi-gcc (Debian package gcc-arm-none-eabi; no newlib: -nostdlib, the mem* functions come from
# libtpcn.a and the soft double arithmetic from libgcc), qemu-system-arm, the rustup target thumbv7em-none-eabihf,
# python3. Logs land in $TPCN_FW_OUT (default /tmp/tpcn-firmware-c).
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$(cd "$here/../.." && pwd)"
model="$root/models/default-a8.tpcn" any=""
for arg in "$@"; do
  case "$arg" in
    --any) any=1 ;;
    -*) echo "unknown argument $arg" >&2; exit 2 ;;
    *) model="$arg" ;;
  esac
done
model="$(realpath "$model")"
# the goldens of the model's activation bits (header bytes 156..160, docs/FORMAT.md): 12 tests/golden/int8, 8 int8-a8
bits="$(od -An -tu4 -j156 -N4 "$model" | tr -d ' ')"
golden="$root/tests/golden/int8"
[ "$bits" = 8 ] && golden="$root/tests/golden/int8-a8"
out="${TPCN_FW_OUT:-/tmp/tpcn-firmware-c}"
mkdir -p "$out"
export CARGO_TERM_COLOR=never
start=$SECONDS

# The engine of main.c and the hosted checker's configuration with the same capacities (ffi_tests/firmware/src/lib.rs).
if [ -n "$any" ]; then
  features=std,float config=float-default script=mps2-an386.ld define=-DTPCN_FW_ENGINE_ANY
else
  features=std,small config=int8-small script=mps2-an386-640k.ld define=-DTPCN_FW_ENGINE_INT8_SMALL
fi

# libtpcn.a for Cortex-M4F: the staticlib, default features (the core's panic handler); the same command as the
# CI's embedded build (docs/C_API.md), so an existing build is reused.
(cd "$root" && nice -n 10 cargo rustc -q --release -p tpcn --lib --crate-type staticlib --target thumbv7em-none-eabihf)
tdir="${CARGO_TARGET_DIR:-$root/target}"
case "$tdir" in /*) ;; *) tdir="$root/$tdir" ;; esac
lib="$tdir/thumbv7em-none-eabihf/release/libtpcn.a"

# The reference: the hosted Rust checker (x86_64) on the same model and scene dump.
(cd "$root/ffi_tests/firmware" && nice -n 10 cargo build -q --release --target-dir ../../target/firmware \
  --target x86_64-unknown-linux-gnu --features "$features" --bin check)
host="$out/host-$config.txt"
"$root/target/firmware/x86_64-unknown-linux-gnu/release/check" "$model" "$here/../firmware/scenes.bin" >"$host"

# The firmware: C11, freestanding, every warning an error; no FMA contraction (the core uses none either).
elf="$out/firmware-c-$config.elf"
arm-none-eabi-gcc -mcpu=cortex-m4 -mthumb -mfloat-abi=hard -mfpu=fpv4-sp-d16 -std=c11 -O2 -Wall -Wextra -Werror \
  -pedantic -ffreestanding -nostdlib -ffp-contract=off -ffunction-sections -fdata-sections -I "$root/include" \
  "$define" -DTPCN_FW_MODEL="\"$model\"" -DTPCN_FW_SCENES="\"$here/../firmware/scenes.bin\"" \
  "$here/main.c" "$here/startup.S" "$here/blobs.S" "$lib" -lgcc \
  -L "$here" -L "$here/../firmware/link" -T "$script" -Wl,--gc-sections -Wl,-z,noexecstack -o "$elf"

log="$out/firmware-c-$config.txt"
status=0
timeout 300 qemu-system-arm -M mps2-an386 -nographic -semihosting-config enable=on,target=native -kernel "$elf" \
  >"$log" 2>&1 || status=$?
if [ "$status" -ne 0 ]; then
  echo "the C firmware exited with status $status:"
  grep -v '^wval' "$log" | tail -5
  exit 1
fi
python3 "$here/../firmware/compare.py" "$host" "$log" --exact --golden "$golden"

# Sizes (bytes): flash = code and constants + the model (+ the initial .data); RAM = .data + .bss; the stack is
# the painted peak of tpcn_predict (the scene dump, test data, is counted nowhere).
arm-none-eabi-size -A "$elf" | awk -v logf="$log" -v secs="$((SECONDS - start))" -v cfg="$config" '
  { s[$1] = $2 }
  END {
    text = s[".vector_table"] + s[".text"] + s[".rodata"] + s[".ARM.exidx"]
    while ((getline l < logf) > 0) if (l ~ /^stack_peak /) { split(l, w, " "); stack = w[2] }
    printf "C firmware (Cortex-M4F, %s): text %d, model %d, data %d, bss %d; flash %d, RAM %d, stack %d (of %d reserved); %d s\n",
      cfg, text, s[".model"], s[".data"], s[".bss"], text + s[".data"] + s[".model"], s[".data"] + s[".bss"], stack,
      s[".stack"], secs
  }'
