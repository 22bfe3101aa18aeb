#!/usr/bin/env bash
# A Python 3.12 virtual environment with mediapipe 0.10.21, for tools/mediapipe_reference.py
# (parity references only: the product never imports mediapipe).  Usage:
#   tools/setup_mediapipe_reference.sh [VENV_DIR]   (default .venv-mediapipe)
set -euo pipefail
cd "$(dirname "$0")/.."
venv="${1:-.venv-mediapipe}"
python312="$(command -v python3.12 || ls -d "$HOME"/.pyenv/versions/3.12*/bin/python3.12 2>/dev/null | tail -1 || true)"
if [[ -z "$python312" ]]; then
    echo "setup_mediapipe_reference: no Python 3.12 found (pyenv install 3.12 gives one)" >&2
    exit 2
fi
"$python312" -m venv "$venv"
"$venv/bin/pip" install -q "mediapipe==0.10.21" "protobuf>=4.25.3,<5"
echo "setup_mediapipe_reference: $venv ready ($("$venv/bin/python" -c 'import mediapipe; print(mediapipe.__version__)'))"
