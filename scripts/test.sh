#!/usr/bin/env bash
# The project's test command: lint, types, architecture contract, the test suite, and the
# SocketCAN (vcan0) tests (inside a VM when this kernel has no CAN; see scripts/vcan-vm.sh).
#   bash scripts/test.sh            everything
#   bash scripts/test.sh --no-vcan  skip the vcan stage (quick local run)
set -uo pipefail
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$repo"
bash scripts/setup.sh || exit 1
py=.venv/bin/python
status=0
step() { echo; echo "== $*"; }

step "ruff"
.venv/bin/ruff check . || status=1
step "mypy (strict)"
.venv/bin/mypy || status=1
step "import-linter (core stays pure)"
.venv/bin/lint-imports || status=1
step "pytest"
"$py" -m pytest -m "not vcan" -p no:cacheprovider
rc=$?
if [[ $rc -eq 5 ]]; then
    echo "pytest collected no tests: that is a failure" >&2
    status=1
elif [[ $rc -ne 0 ]]; then
    status=1
fi
if [[ "${1:-}" != "--no-vcan" ]]; then
    step "vcan stage (SocketCAN vcan0)"
    if [[ -f .ci/vm-stage.sh ]]; then
        bash .ci/vm-stage.sh || status=1
    else
        echo "no .ci/vm-stage.sh: vcan stage missing" >&2
        status=1
    fi
fi
echo
if [[ $status -eq 0 ]]; then echo "test.sh: all stages passed"; else echo "test.sh: FAILED" >&2; fi
exit $status
