#!/usr/bin/env bash
# The f32 / f16 / int8 accuracy table of docs/QUANTIZATION.md for two safetensors files: converts each to f32, f16
# and int8 (calibrated on its own train split), evaluates every blob, and prints one markdown row per model and
# split with each metric as `f32 / f16 (change) / int8 (change)`, then the largest int8 change of each row.
#
#   tools/quant_table.sh [-a AV1.safetensors] [-s SYNTH.safetensors] [-o OUTDIR] [-x] [-- INT8 CONVERT FLAGS...]
#
#   -a  the AV1 model       (default models/av1-history.safetensors, the shipped model), calibrated on $TPCN_AV1_TRAIN; `-a -` skips it
#   -s  the synthetic model (default models/synthetic.safetensors),  calibrated on $TPCN_SYNTH_TRAIN; `-s -` skips it
#   -o  where the blobs, logs and JSON results go (default a new temporary directory)
#   -x  in-domain rows only (AV1 model on $TPCN_AV1_VAL, synthetic model on $TPCN_SYNTH_TEST); without it the
#       cross-domain rows are added too
#   flags after `--` replace the int8 conversion flags of the shipped model ($INT8_FLAGS below)
#
# Splits (environment, required for the rows that use them): TPCN_AV1_TRAIN, TPCN_AV1_VAL, TPCN_SYNTH_TRAIN,
# TPCN_SYNTH_TEST (.tpcnd files, docs/DATA.md); TPCN_TOOLS=a tpcn-tools
# binary to use instead of building target/release/tpcn-tools. Calibration always
# reads a train split, evaluation the validation / test split. Needs python3 for the table. About 6 minutes on
# the 2-core host (the synthetic test split dominates).
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
av1="$root/models/av1-history.safetensors"
syn="$root/models/synthetic.safetensors"
out=""
cross=1
while getopts "a:s:o:x" opt; do
  case $opt in
    a) av1="$OPTARG" ;;
    s) syn="$OPTARG" ;;
    o) out="$OPTARG" ;;
    x) cross=0 ;;
    *) sed -n '2,20p' "$0" >&2; exit 2 ;;
  esac
done
shift $((OPTIND - 1))
[ "${1:-}" = "--" ] && shift
# the int8 flags of the shipped conversion (tools/make_default_model.sh uses the same)
INT8_FLAGS=(--calib-method max --equalize 0.5 --bias-correct 1 --head-fit)
[ $# -gt 0 ] && INT8_FLAGS=("$@")
av1_train="${TPCN_AV1_TRAIN:?set TPCN_AV1_TRAIN to the split (.tpcnd, docs/DATA.md)}"
av1_val="${TPCN_AV1_VAL:?set TPCN_AV1_VAL to the split (.tpcnd, docs/DATA.md)}"
syn_train="${TPCN_SYNTH_TRAIN:?set TPCN_SYNTH_TRAIN to the split (.tpcnd, docs/DATA.md)}"
syn_test="${TPCN_SYNTH_TEST:?set TPCN_SYNTH_TEST to the split (.tpcnd, docs/DATA.md)}"
models=()
[ "$av1" != - ] && models+=(av1)
[ "$syn" != - ] && models+=(syn)
for f in "$av1_train" "$av1_val" "$syn_train" "$syn_test"; do
  [ -f "$f" ] || { echo "quant_table.sh: $f does not exist" >&2; exit 1; }
done
for f in "$av1" "$syn"; do
  [ "$f" = - ] || [ -f "$f" ] || { echo "quant_table.sh: $f does not exist" >&2; exit 1; }
done
sha() { if [ "$1" = - ]; then echo skipped; else sha256sum "$1" | cut -c1-12; fi; }
[ -n "$out" ] || out="$(mktemp -d /tmp/quant_table.XXXXXX)"
mkdir -p "$out"
bin="${TPCN_TOOLS:-}"
if [ -z "$bin" ]; then
  (cd "$root" && nice -n 10 cargo build --release -q -p tpcn-tools)
  bin="$root/target/release/tpcn-tools"
fi
echo "weights: $av1 ($(sha "$av1")), $syn ($(sha "$syn")); int8 flags: ${INT8_FLAGS[*]}; results in $out" >&2

rows=()
for m in "${models[@]}"; do
  if [ $m = av1 ]; then w="$av1"; name="$(basename "$av1" .safetensors)"; calib="$av1_train"; else w="$syn"; name=synthetic; calib="$syn_train"; fi
  for p in f32 f16; do
    nice -n 10 "$bin" convert --weights "$w" --out "$out/$name.$p.tpcn" --precision $p >/dev/null
  done
  nice -n 10 "$bin" convert --weights "$w" --out "$out/$name.int8.tpcn" --precision int8 --calib "$calib" \
    "${INT8_FLAGS[@]}" >/dev/null 2>"$out/$name.int8.log"
  if [ $m = av1 ]; then splits=(av1_val); [ $cross = 1 ] && splits+=(synth_test); else splits=(synth_test); [ $cross = 1 ] && splits=(av1_val synth_test); fi
  for d in "${splits[@]}"; do
    if [ "$d" = av1_val ]; then data="$av1_val"; else data="$syn_test"; fi
    for p in f32 f16 int8; do
      nice -n 10 "$bin" eval --model "$out/$name.$p.tpcn" --data "$data" --json >"$out/$name.$d.$p.json"
    done
    rows+=("$name $d")
  done
done

python3 - "$out" "${rows[@]}" <<'PY'
import json, sys
out, rows = sys.argv[1], sys.argv[2:]
ks = ["minADE6", "minFDE6", "MR6", "minADE1", "minFDE1", "MR1"]
print("| model | split | " + " | ".join(ks) + " | largest int8 change |")
print("|---|---|" + "---|" * (len(ks) + 1))
for r in rows:
    name, d = r.split()
    v = {p: json.load(open(f"{out}/{name}.{d}.{p}.json")) for p in ("f32", "f16", "int8")}
    def rel(p, k):
        a, b = v["f32"][k], v[p][k]
        return 100.0 * (b - a) / a if a else 0.0
    cells = []
    for k in ks:
        fmt = "{:.3f}" if k.startswith("MR") else "{:.4f}"
        cells.append(f"{fmt.format(v['f32'][k])} / {fmt.format(v['f16'][k])} ({rel('f16', k):+.2f}%) / "
                     f"{fmt.format(v['int8'][k])} ({rel('int8', k):+.2f}%)")
    worst = max(abs(rel("int8", k)) for k in ks)
    print(f"| {name} | {d} ({v['f32']['scenes']}) | " + " | ".join(cells) + f" | {worst:.2f}% |")
PY
