#!/usr/bin/env bash
# The ablation, lever and learning-curve runs of docs/ACCURACY.md (issue 12): AV1 train split, one short schedule
# (4 epochs; the learning-curve runs take the same number of steps), small widths (32/16/16, head 128), one run at a
# time on one CPU thread, each followed by evaluate.py on the whole validation split. Re-running skips finished runs.
#   tools/reference/ablations.sh [RUNS_DIR [NAME...]]   (only the named runs, if any; TPCN_AV1_TRAIN, TPCN_AV1_VAL:
#   the splits; PYTHON: the venv's python). Two invocations with disjoint names can share a 2-core machine.
set -euo pipefail
cd "$(dirname "$0")/../.."
R="${1:?usage: ablations.sh RUN_DIR}"
ONLY=" ${*:2} "
P="${PYTHON:-python}"
TRAIN="${TPCN_AV1_TRAIN:?set TPCN_AV1_TRAIN to the split (.tpcnd, docs/DATA.md)}"
VAL="${TPCN_AV1_VAL:?set TPCN_AV1_VAL to the split (.tpcnd, docs/DATA.md)}"
mkdir -p "$R"
COMMON=(--data "$TRAIN" --val "$VAL" --val-scenes 200 --batch 8 --threads 1 --seed 1 --clip 5 --head-lr-mult 1
  --target-weight 4 --width 32 --bottleneck 16 --temporal 16 --head 128)
run() {
  local name=$1; shift
  [ -f "$R/$name/done" ] && return 0
  [ "$ONLY" != "  " ] && [[ "$ONLY" != *" $name "* ]] && return 0
  "$P" tools/reference/train.py "${COMMON[@]}" --out "$R/$name" "$@" > "$R/$name.log" 2>&1
  "$P" tools/reference/evaluate.py "$R/$name/last.pt" "$VAL" --out "$R/$name/eval.json" > /dev/null
  touch "$R/$name/done"
}
E=(--epochs 4)
run full "${E[@]}"                                                   # point + voxel + MIL + pooling + augmentation
run lc25 --epochs 16 --limit 625                                    # learning curve: 25 % of the scenes
run lc50 --epochs 8 --limit 1250                                    # 50 %
run top1 "${E[@]}" --top1-weight 0.5                               # lever: regress the top-ranked mode too (K = 1)
run partial "${E[@]}" --partial                                     # lever: partial futures in the loss
run point "${E[@]}" --ablate no_voxel,no_mil,no_pool --no-augment   # point branch only
run voxel "${E[@]}" --ablate no_point,no_mil,no_pool --no-augment   # voxel branch only
run both "${E[@]}" --ablate no_mil,no_pool --no-augment             # both branches
run mil "${E[@]}" --ablate no_pool --no-augment                     # + multi-interval learning
run pool "${E[@]}" --no-augment                                     # + instance pooling (no augmentation)
run mirror "${E[@]}" --mirror                                       # lever: mirroring
run int2 "${E[@]}" --intervals 2                                    # intervals [2] (full: [2,4,6,8,16])
run int24 "${E[@]}" --intervals 2,4                                 # the interval table: [2, 4]
run int246 "${E[@]}" --intervals 2,4,6                              # [2, 4, 6]
run int2468 "${E[@]}" --intervals 2,4,6,8                           # [2, 4, 6, 8]
run noise0 "${E[@]}" --aug-noise 0                                  # augmentation without the position noise
run rankcls "${E[@]}" --rank cls                                    # the paper's loss design: ranking by classification
run full_s2 "${E[@]}" --seed 2                                      # the same two with another seed (run-to-run noise)
run rankcls_s2 "${E[@]}" --rank cls --seed 2
run retarget "${E[@]}" --retarget 0.5 --retarget-min-move 5        # lever: half of the scenes from a moving agent's frame
run retarget_s2 "${E[@]}" --retarget 0.5 --retarget-min-move 5 --seed 2
run w64 "${E[@]}" --width 64 --bottleneck 32 --temporal 32 --head 128     # capacity: the shipped widths
run w128 "${E[@]}" --width 128 --bottleneck 64 --temporal 64 --head 256   # capacity: twice the shipped widths
