#!/usr/bin/env bash
# Measure the FaceMesh lift calibration for every Table 1 row's nets, for `bench table1 --set`
# on a FaceMesh held-out set.
#
# Why: the calibration (bias, gain, ModelNet's mean Delta_0^S) belongs to the nets it was
# measured with.  Read through the shipped one, a row's FaceMesh lift is corrected with another
# net's bias and mean (on the Cycles FaceMesh set row B reads 0.026 mm worse than the prior
# through the final row's calibration, level with it through its own; docs/training.md,
# Table 1).  `bench table1` reads ROOT/<row>/facemesh_lift.npz when it exists.
#
#   tools/calibrate_table1_rows.sh [ROOT]      (default out/table1)
#
# Each row's nets are exported to ROOT/<row>/nets (ONNX, parity-checked), then calibrated on the
# Workbench renders cached in RENDERS (default out/calib_renders: rendered once, ~30 min on 2
# cores, then ~1.5 min per row).  A row whose calibration is newer than its checkpoint is skipped,
# and so is A_prior: with its shape corrections off its nets never add the lift.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=.venv/bin/python
ROOT=${1:-out/table1}
RENDERS=${RENDERS:-out/calib_renders}
for row in B_blendshapes C_albedo D_parsing final; do
    checkpoint="$ROOT/$row/checkpoint.safetensors"
    calibration="$ROOT/$row/facemesh_lift.npz"
    [ -f "$checkpoint" ] || { echo "$row: no checkpoint, skipped"; continue; }
    if [ -f "$calibration" ] && [ "$calibration" -nt "$checkpoint" ]; then
        echo "$row: calibration up to date"
        continue
    fi
    "$PY" -m ml_backend.cli export "$checkpoint" --models "$ROOT/$row/nets"
    "$PY" tools/calibrate_facemesh_lift.py --identities 24 --frames 24 --models "$ROOT/$row/nets" \
        --renders "$RENDERS" --out "$calibration" | tail -6
done
