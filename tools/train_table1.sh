#!/usr/bin/env bash
# Train every row of the paper's Table 1, then print the table.
#
# Rows share one TrackNet warm-up (row A's configuration: the template prior, TrackNet and the
# mean albedo only), then each row -- A included -- continues from it for the same number of
# steps with its own switches, all five in parallel with one thread each.  Every row thus sees
# the same samples and the same TrackNet start; only the row's switches differ.
#
#   tools/train_table1.sh [ROOT]         (default out/table1; reruns resume)
#
# Environment: WARM_STEPS, ROW_STEPS (stage 1 steps after the warm-up), STAGE2_STEPS, BUDGET_MIN
# (hard stop per row, minutes), DEVICE (cpu or cuda; with a GPU the five rows share it),
# WARM_FROM (an existing row-A checkpoint to use as the warm-up instead of training one; the
# rows then continue from its step), ROWS (the rows to train, default all five; rows not
# trained must already be in ROOT for the table), LOSS (space-separated NAME=VALUE overrides of
# LossWeights for the rows, e.g. LOSS="parsing_to_identity=0"), CORPUS (the same for CorpusConfig,
# e.g. CORPUS="parsing_target=crop_render").  Defaults are the schedule of
# the shipped weights.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=.venv/bin/python
ROOT=${1:-out/table1}
WARM_STEPS=${WARM_STEPS:-2900}
ROW_STEPS=${ROW_STEPS:-1150}
STAGE2_STEPS=${STAGE2_STEPS:-200}
BUDGET_MIN=${BUDGET_MIN:-150}
DEVICE=${DEVICE:-cpu}
WARM_FROM=${WARM_FROM:-}
ROWS=${ROWS:-A_prior B_blendshapes C_albedo D_parsing final}
ROW_ARGS=()
for item in ${LOSS:-}; do ROW_ARGS+=(--loss "$item"); done
for item in ${CORPUS:-}; do ROW_ARGS+=(--corpus "$item"); done
mkdir -p "$ROOT"

if [ -n "$WARM_FROM" ]; then
    WARM="$WARM_FROM"
    WARM_STEPS=$("$PY" -c "import sys; from ml_backend.train.checkpoint import read_metadata; \
print(read_metadata(__import__('pathlib').Path(sys.argv[1]))[1]['step'])" "$WARM")
else
    WARM="$ROOT/warm/checkpoint.safetensors"
    nice -n 5 "$PY" -m ml_backend.cli train --ablation A_prior --stage1-steps "$WARM_STEPS" --stage2-steps 0 \
        --out "$ROOT/warm" --no-export --threads 2 --device "$DEVICE" --progress-json > "$ROOT/warm.log" 2>&1
fi
STAGE1=$((WARM_STEPS + ROW_STEPS))
pids=()
for row in $ROWS; do
    nice -n 5 "$PY" -m ml_backend.cli train --ablation "$row" --init-from "$WARM" \
        --stage1-steps "$STAGE1" --stage2-steps "$STAGE2_STEPS" --time-budget-min "$BUDGET_MIN" \
        --out "$ROOT/$row" --no-export --threads 1 --device "$DEVICE" ${ROW_ARGS[@]+"${ROW_ARGS[@]}"} \
        --progress-json > "$ROOT/$row.log" 2>&1 &
    pids+=($!)
done
for pid in "${pids[@]}"; do wait "$pid"; done
"$PY" -m ml_backend.cli bench table1 --root "$ROOT" | tee "$ROOT/table1.txt"
