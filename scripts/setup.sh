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
# `hil report`'s browser test opens index.html in Debian's headless chromium through its
# chromedriver: installed here when missing (as root with apt-get), skipped when present.
if ! command -v chromium >/dev/null 2>&1 || ! command -v chromedriver >/dev/null 2>&1; then
    if [[ "$(id -u)" -eq 0 ]] && command -v apt-get >/dev/null 2>&1; then
        echo "setup: installing chromium and chromium-driver (apt-get, for the report test)"
        { apt-get update -q && DEBIAN_FRONTEND=noninteractive apt-get install -y -q \
              chromium chromium-driver; } >/dev/null 2>&1 \
            || echo "setup: apt-get could not install chromium chromium-driver" >&2
    else
        echo "setup: chromium/chromedriver missing and not root: the report's browser test" \
             "is skipped (with CI set it fails)" >&2
    fi
fi
.venv/bin/python -c "import hil, firmware_model, can, cantools, can_remote, rich" \
    || { echo "setup: the venv is incomplete (see pip output above)" >&2; exit 1; }
echo "setup: .venv ready ($(.venv/bin/python --version)); run .venv/bin/hil --help"
