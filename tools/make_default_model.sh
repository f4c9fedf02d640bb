#!/usr/bin/env bash
# Rebuilds the shipped int8 model (docs/QUANTIZATION.md, "The shipped model") from the committed safetensors
# models/av1-history.safetensors and the AV1 train split with the flags of docs/QUANTIZATION.md (the same as
# tools/quant_table.sh), and checks that it is byte-identical to models/default.tpcn. A few minutes on 2 cores.
#   TPCN_AV1_TRAIN=<av1_train.tpcnd> tools/make_default_model.sh [OUT]      (the split: docs/DATA.md)
set -euo pipefail
cd "$(dirname "$0")/.."
out="${1:-$(mktemp -d)/default.tpcn}"
cargo run --release -q -p tpcn-tools -- convert --weights models/av1-history.safetensors --out "$out" \
  --precision int8 --calib "${TPCN_AV1_TRAIN:?set TPCN_AV1_TRAIN to the AV1 train split (.tpcnd, docs/DATA.md)}" \
  --calib-method max --equalize 0.5 --bias-correct 1 --head-fit
cmp "$out" models/default.tpcn
echo "$out is identical to models/default.tpcn"
