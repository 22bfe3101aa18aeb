#!/usr/bin/env bash
# Create or refresh .venv on Python 3.13 from requirements.lock; idempotent.
#
# bpy 5.2.x from PyPI needs exactly CPython 3.13.  We look for `python3.13` on
# PATH, then among pyenv's installed versions.  A stamp keyed on the lock and
# pyproject.toml makes a second run take well under a second.
set -euo pipefail
cd "$(dirname "$0")/.."

VENV=.venv
LOCK=requirements.lock
STAMP="$VENV/.facepersona-setup-stamp"
want_key=$(cat "$LOCK" pyproject.toml | sha256sum | cut -d' ' -f1)

if [[ -f "$STAMP" && "$(cat "$STAMP")" == "$want_key" && -x "$VENV/bin/python" ]]; then
    exit 0
fi

is_313() { "$1" -c 'import sys; raise SystemExit(sys.version_info[:2] != (3, 13))' 2>/dev/null; }

find_python313() {
    local candidate
    for candidate in "${FACEPERSONA_PYTHON:-}" "$(command -v python3.13 || true)"; do
        if [[ -n "$candidate" && -x "$candidate" ]] && is_313 "$candidate"; then
            echo "$candidate"; return 0
        fi
    done
    local root=""
    if command -v pyenv >/dev/null 2>&1; then root=$(pyenv root 2>/dev/null || true); fi
    [[ -n "$root" ]] || root="${PYENV_ROOT:-$HOME/.pyenv}"
    for candidate in $(ls -d "$root"/versions/3.13.* 2>/dev/null | sort -V -r); do
        if [[ -x "$candidate/bin/python3.13" ]] && is_313 "$candidate/bin/python3.13"; then
            echo "$candidate/bin/python3.13"; return 0
        fi
    done
    return 1
}

if [[ -x "$VENV/bin/python" ]] && ! is_313 "$VENV/bin/python"; then
    echo "setup: $VENV is not Python 3.13; recreating it" >&2
    rm -rf "$VENV"
fi

if [[ ! -x "$VENV/bin/python" ]]; then
    if ! PY=$(find_python313); then
        cat >&2 <<'MSG'
setup: no Python 3.13 found.
  bpy 5.2 (Blender as a Python module) needs exactly CPython 3.13.  Install one, then rerun:
    * with pyenv:      pyenv install 3.13     (https://github.com/pyenv/pyenv)
    * on Debian/Ubuntu: apt-get install python3.13 python3.13-venv   (where your release has it)
    * or point FACEPERSONA_PYTHON at a python3.13 executable: FACEPERSONA_PYTHON=/path/to/python3.13 make test
MSG
        exit 1
    fi
    echo "setup: creating $VENV with $PY"
    "$PY" -m venv "$VENV"
fi

# The locked dependencies take ~7.5 GB once installed (torch's CUDA libraries most of it) and pip
# needs room to unpack them: refuse early, with the fix, instead of failing halfway.
NEED_GB=10
free_kb=$(df -Pk . | awk 'NR == 2 {print $4}')
if [[ -n "$free_kb" && "$free_kb" -lt $((NEED_GB * 1024 * 1024)) ]]; then
    echo "setup: only $((free_kb / 1024 / 1024)) GB free on $(df -P . | awk 'NR == 2 {print $6}'); installing the dependencies needs about ${NEED_GB} GB." >&2
    echo "  Free some space (old clones, caches such as ~/.cache/pip) and run the command again." >&2
    exit 1
fi

echo "setup: installing dependencies from $LOCK (torch brings ~5 GB of CUDA libraries; that is expected)"
"$VENV/bin/python" -m pip install --quiet --upgrade pip
"$VENV/bin/python" -m pip install --quiet -r "$LOCK"
"$VENV/bin/python" -m pip install --quiet --no-deps --no-build-isolation -e .
echo "$want_key" > "$STAMP"
echo "setup: done ($("$VENV/bin/python" -V), $("$VENV/bin/python" -c 'import bpy; print("bpy", bpy.app.version_string)' 2>/dev/null))"
