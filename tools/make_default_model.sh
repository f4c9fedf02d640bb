#!/usr/bin/env bash
# Rebuilds the shipped int8 models (docs/QUANTIZATION.md, "The shipped model") from the committed safetensors
# models/av1-history.safetensors and the AV1 train split with the flags of docs/QUANTIZATION.md (the same as
# tools/quant_table.sh), and checks that they are byte-identical to the committed ones: models/default.tpcn (12-bit
# activations, every engine but the small int8 kind) and models/default-a8.tpcn (8-bit activations: the same
# weights for the engines with 8-bit activation words, TPCN_ENGINE_INT8_SMALL and the firmware's int8-small
# configuration). A few minutes on 2 cores.
#   TPCN_AV1_TRAIN=<av1_train.tpcnd> tools/make_default_model.sh [OUT_DIR]      (the split: docs/DATA.md)
set -euo pipefail
cd "$(dirname "$0")/.."
dir="${1:-$(mktemp -d)}"
mkdir -p "$dir"
for v in "12 default" "8 default-a8"; do
  set -- $v
  cargo run --release -q -p tpcn-tools -- convert --weights models/av1-history.safetensors --out "$dir/$2.tpcn" \
    --precision int8 --calib "${TPCN_AV1_TRAIN:?set TPCN_AV1_TRAIN to the AV1 train split (.tpcnd, docs/DATA.md)}" \
    --calib-method max --equalize 0.5 --bias-correct 1 --head-fit --act-bits "$1"
  cmp "$dir/$2.tpcn" "models/$2.tpcn"
  echo "$dir/$2.tpcn is identical to models/$2.tpcn"
done
