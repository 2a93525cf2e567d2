#!/usr/bin/env bash
# Create .venv (Python 3.11) if needed and install safe-exo with the pinned constraints.
# Usage: scripts/setup.sh [extras], e.g. scripts/setup.sh dev,ray
set -euo pipefail
cd "$(dirname "$0")/.."
extras="${1:-}"
py="${PYTHON:-python3.11}"
command -v "$py" >/dev/null 2>&1 || py=python3
if [ ! -x .venv/bin/python ]; then
    "$py" -m venv .venv
fi
stamp=".venv/.installed-${extras:-base}"
if [ ! -f "$stamp" ] || [ pyproject.toml -nt "$stamp" ] || [ constraints.txt -nt "$stamp" ]; then
    .venv/bin/python -m pip install --quiet --upgrade pip
    spec="."
    [ -n "$extras" ] && spec=".[$extras]"
    # setuptools' "Editable installation." notice is a warning pip prints despite --quiet;
    # silence that one message only (errors and every other warning stay visible).
    PYTHONWARNINGS="${PYTHONWARNINGS:+$PYTHONWARNINGS,}ignore:Editable installation.:UserWarning" \
        .venv/bin/python -m pip install --quiet -c constraints.txt -e "$spec"
    touch "$stamp"
fi
