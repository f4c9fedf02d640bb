#!/usr/bin/env bash
# Rebuilds the shipped int8 model (docs/QUANTIZATION.md, "The shipped model") from the committed safetensors and
# the AV1 train split with the flags of docs/QUANTIZATION.md (the same as tools/quant_table.sh), and checks that it is
# byte-identical to models/default.tpcn. About 3 minutes on 2 cores.
#   tools/make_default_model.sh [OUT]      (TPCN_AV1_TRAIN: the train split, default /work/data/av1_train.tpcnd)
set -euo pipefail
cd "$(dirname "$0")/.."
out="${1:-/tmp/tpcn-default.tpcn}"
cargo run --release -q -p tpcn-tools -- convert --weights models/av1-agents.safetensors --out "$out" \
  --precision int8 --calib "${TPCN_AV1_TRAIN:-/work/data/av1_train.tpcnd}" \
  --calib-method max --equalize 0.5 --bias-correct 1 --head-fit
cmp "$out" models/default.tpcn
echo "$out is identical to models/default.tpcn"
