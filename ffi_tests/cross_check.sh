#!/usr/bin/env bash
# Cross-compiling check of the CMake package (docs/C_API.md, "Cross-compiling"): builds the planner example
# (ffi_tests/examples) with CMake for the host and, with cmake/toolchains/aarch64-linux-gnu.cmake, for aarch64 Linux
# (libtpcn.a for aarch64-unknown-linux-gnu, derived from the toolchain), runs both on the shipped model and an AV1
# fixture log (aarch64 under qemu-aarch64) and requires the same forecasts, line for line (latencies aside).
# Needs: cmake, c++, g++-aarch64-linux-gnu, qemu-user, `rustup target add aarch64-unknown-linux-gnu`.
# Usage: ffi_tests/cross_check.sh [WORK_DIR]   (run from the repository root)
set -euo pipefail
root="$(pwd)"
work="${1:-$(mktemp -d)}"
rm -rf "$work" && mkdir -p "$work"
model="$root/models/default.tpcn" log="$root/tests/fixtures/av1/3463.csv"

# TPCN_CARGO_TARGET_DIR: the workspace's target/ (the host archive is the one the C tests built)
cmake -S ffi_tests/examples -B "$work/host" -DCMAKE_BUILD_TYPE=Release -DTPCN_CARGO_TARGET_DIR="$root/target" \
  >/dev/null
cmake --build "$work/host" >/dev/null
# every source of the core is a dependency of the archive (src/quant/*.rs was once missed)
for f in src/quant/net.rs src/ffi/state.rs src/lib.rs; do
  grep -rqF "$root/$f" "$work/host/tpcn/CMakeFiles/tpcn_cargo_build.dir/build.make" || {
    echo "cross_check: $f is not a dependency of libtpcn.a"; exit 1; }
done
# the archive is the no_std core alone: a fully static link needs nothing more and warns about nothing (an archive
# with Rust's std warned about getaddrinfo and friends)
lib="$root/target/release/libtpcn.a"
c++ -std=c++17 -static ffi_tests/examples/planner.cpp -I include "$lib" -o "$work/planner-static" 2>"$work/static.log"
if grep -qi warning "$work/static.log"; then cat "$work/static.log"; echo "cross_check: -static link warns"; exit 1; fi
"$work/planner-static" "$model" "$log" >/dev/null

cmake -S ffi_tests/examples -B "$work/aarch64" -DCMAKE_BUILD_TYPE=Release -DTPCN_CARGO_TARGET_DIR="$root/target" \
  -DCMAKE_TOOLCHAIN_FILE="$root/cmake/toolchains/aarch64-linux-gnu.cmake" >/dev/null
grep -q '^TPCN_RUST_TARGET:STRING=aarch64-unknown-linux-gnu$' "$work/aarch64/CMakeCache.txt"
cmake --build "$work/aarch64" >/dev/null

file "$work/aarch64/planner" | grep -q 'ARM aarch64'
strip_latency() { sed -E 's/ (latency_us|mean_latency_us|max_latency_us)=[0-9]+//g'; }
"$work/host/planner" "$model" "$log" | strip_latency >"$work/host.txt"
qemu-aarch64 -L /usr/aarch64-linux-gnu "$work/aarch64/planner" "$model" "$log" | strip_latency >"$work/aarch64.txt"
test -s "$work/host.txt"
if ! cmp -s "$work/host.txt" "$work/aarch64.txt"; then
  diff "$work/host.txt" "$work/aarch64.txt" | head -20
  echo "cross_check: the aarch64 planner differs from the host's"
  exit 1
fi
echo "cross_check: planner for aarch64 (CMake toolchain file, qemu-aarch64): $(grep -c '^step' "$work/host.txt") steps" \
  "identical to the host's"
