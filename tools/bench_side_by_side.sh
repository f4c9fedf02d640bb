#!/usr/bin/env bash
# Times two builds of tpcn-tools side by side (docs/PERFORMANCE.md, "Jobs compiled for AVX2"): in each round both
# run `tpcn-tools bench --clock cpu` at the same time, one pinned to each of the first two cores (`taskset`), and
# the cores are swapped every round, so that both see the same load from the rest of a shared host; prints each
# round's two mean latencies (ms per scene) and the mean of the ratios B / A. Needs 2 cores and `taskset`.
#   tools/bench_side_by_side.sh ROUNDS TOOLS_A TOOLS_B MODEL DATA [more bench arguments, e.g. --passes 2]
set -euo pipefail
if [ $# -lt 5 ]; then
  sed -n 2,6p "$0" >&2
  exit 2
fi
rounds=$1 a=$2 b=$3 model=$4 data=$5
shift 5
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
mean() { sed -n 's/^latency .* mean \([0-9.]*\) ms.*/\1/p' "$1"; }
for i in $(seq "$rounds"); do
  ca=$((i % 2)) cb=$(((i + 1) % 2))
  taskset -c "$ca" "$a" bench --model "$model" --data "$data" --clock cpu "$@" >"$out/a" 2>&1 &
  taskset -c "$cb" "$b" bench --model "$model" --data "$data" --clock cpu "$@" >"$out/b" 2>&1
  wait
  echo "$(mean "$out/a") $(mean "$out/b")"
done | awk '{print; if ($1 > 0) {s += $2 / $1; n++}} END {if (n) printf "mean ratio B/A %.3f over %d rounds\n", s / n, n}'
