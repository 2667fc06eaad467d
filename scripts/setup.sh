#!/usr/bin/env bash
# Set up (or refresh) the project's virtual environment in .venv: the bench and its dev tools.
# Idempotent; pass --fresh to rebuild the venv from nothing.
set -euo pipefail
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$repo"
python="${PYTHON:-python3}"
if [[ "${1:-}" == "--fresh" ]]; then
    rm -rf .venv
fi
if [[ ! -x .venv/bin/python ]]; then
    "$python" -m venv .venv
fi
.venv/bin/python -m pip install -q --disable-pip-version-check -U pip 2>&1 | grep -v "is ignored" || true
.venv/bin/python -m pip install -q --disable-pip-version-check -e '.[dev]' 2>&1 | grep -v "is ignored" || true
.venv/bin/python -c "import hil, firmware_model, can, cantools, can_remote, rich" \
    || { echo "setup: the venv is incomplete (see pip output above)" >&2; exit 1; }
echo "setup: .venv ready ($(.venv/bin/python --version)); run .venv/bin/hil --help"
