#!/usr/bin/env bash
# CI stage: the `vcan` tests on a real SocketCAN vcan0, none skipped.
#
#   bash .ci/vm-stage.sh                 # from .ci/run, after the host tests; takes no arguments
#
# Where the host kernel has SocketCAN (a user's machine): runs `pytest -m vcan` right here, on
# vcan0 (brought up with scripts/vcan-up.sh when missing and we are root).
# Where it has none (this project's machines, CI): runs it inside a VM with a real vcan0 through
# scripts/vcan-vm.sh (stock Debian kernel, qemu software emulation, virtme-ng).
#
# Fails when pytest fails, when it ran no test (exit 5 included), or when any vcan test was
# skipped, failed or errored. Prints how many passed and how long the stage took.
#
# Environment (optional): VM_STAGE_MODE=auto|vm|host (default auto), VCAN_CHANNEL (vcan0),
# VCAN_VM_TIMEOUT (default here 2400 s), and everything scripts/vcan-vm.sh reads.
set -euo pipefail

REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd -P)"
cd "$REPO"
VENV="$REPO/.venv"
PY="$VENV/bin/python"
CH="${VCAN_CHANNEL:-vcan0}"
MODE="${VM_STAGE_MODE:-auto}"
export VCAN_CHANNEL="$CH"

say() { printf '[vm-stage] %s\n' "$*"; }
fail() { say "FAILED: $*"; exit 1; }

[[ -x "$PY" ]] || fail "no project venv at $VENV (run the install step first)"
t0="$(date +%s)"

host_vcan() {  # 0 when this kernel has AF_CAN and $CH is an up CAN interface
    "$PY" - "$CH" <<'EOF'
import socket, sys
from pathlib import Path
ch = sys.argv[1]
try:
    socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW).close()
except (AttributeError, OSError):
    sys.exit(2)   # no SocketCAN in this kernel
d = Path("/sys/class/net") / ch
if not d.exists() or int((d / "type").read_text()) != 280 or not int((d / "flags").read_text(), 16) & 1:
    sys.exit(1)   # SocketCAN, but no (up) vcan0
EOF
}

if [[ "$MODE" == auto ]]; then
    set +e; host_vcan; hv=$?; set -e
    if [[ $hv -eq 0 ]]; then
        MODE=host
    elif [[ $hv -eq 1 ]] && bash scripts/vcan-up.sh "$CH"; then
        MODE=host
    else
        [[ $hv -eq 2 ]] && say "host kernel $(uname -r) has no SocketCAN (AF_CAN): running the vcan tests in a VM"
        [[ $hv -eq 1 ]] && say "host has SocketCAN but no usable $CH: running the vcan tests in a VM"
        MODE=vm
    fi
fi

# Which files hold vcan tests: collected on the host (cheap), so that inside the slow VM pytest
# imports only those (collecting the whole tree there costs ~30 s more). Falls back to tests/vcan.
# Hypothesis's pytest plugin is left out there: importing it costs ~9 s in the VM.
mapfile -t files < <("$PY" -m pytest --collect-only -q -m vcan -p no:cacheprovider 2>/dev/null \
    | sed -n 's/^\([^ :]*\.py\)::.*/\1/p' | sort -u)
[[ ${#files[@]} -gt 0 ]] || files=(tests/vcan)
say "vcan test files: ${files[*]}"

OUT="$(mktemp -d "${TMPDIR:-/tmp}/vm-stage.XXXXXX")"
trap 'rm -rf "$OUT"' EXIT
JUNIT="$OUT/junit.xml"
pytest_cmd=(python -m pytest -m vcan -p no:cacheprovider -p no:hypothesispytest -rA --durations=0
            --junitxml="$JUNIT" -o junit_family=xunit2 "${files[@]}")
# The VM reads the repo read-only (scripts/vcan-vm.sh, "Cached root"): its bytecode is compiled
# here, where it takes seconds, not once per process in the emulated guest (the collection
# above wrote pytest's own for the test files).
"$PY" -m compileall -q hil firmware_model tests >/dev/null || true
# Only what needs a real vcan0 runs here (the emulated VM is ~10x slower): the paper's
# acceptance tests and the examples/ suite run on the host (pytest, scripts/test.sh), on the
# embedded hub, in lockstep and offline; the lockstep bench on vcan0 equal to its offline twin
# is tests/vcan/test_vcan_bench.py, so the bus path over SocketCAN stays covered.
both_cmd="$(printf '%q ' "${pytest_cmd[@]}")"

if [[ "$MODE" == host ]]; then
    if ! command -v candump >/dev/null; then
        if [[ "$(id -u)" -eq 0 ]] && command -v apt-get >/dev/null; then
            say "installing can-utils (candump)"
            DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends can-utils >/dev/null \
                || { apt-get update -q >/dev/null && DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends can-utils >/dev/null; }
        else
            say "warning: candump missing (install can-utils): its test will fail"
        fi
    fi
    say "running the vcan tests on this host's $CH"
    set +e
    PATH="$VENV/bin:$PATH" VIRTUAL_ENV="$VENV" "${pytest_cmd[@]}"
    rc=$?
    set -e
    where="host $CH"
elif [[ "$MODE" == vm ]]; then
    export VCAN_VM_TIMEOUT="${VCAN_VM_TIMEOUT:-2400}"
    export VCAN_VM_RWDIRS="${VCAN_VM_RWDIRS:-} $OUT"
    export VCAN_VM_TIMES_FILE="$OUT/times"
    set +e
    bash scripts/vcan-vm.sh "$both_cmd"
    rc=$?
    set -e
    where="VM $CH"
else
    fail "VM_STAGE_MODE must be auto, vm or host (got '$MODE')"
fi
elapsed=$(( $(date +%s) - t0 ))

# Count from pytest's own report: a skipped vcan test is a failure here, and so is none at all.
counts="$("$PY" - "$JUNIT" <<'EOF' 2>/dev/null || echo "missing"
import sys, xml.etree.ElementTree as ET
suites = []
for path in sys.argv[1:]:
    root = ET.parse(path).getroot()
    suites += [root] if root.tag == "testsuite" else root.findall("testsuite")
t = {k: sum(int(s.get(k, 0)) for s in suites) for k in ("tests", "failures", "errors", "skipped")}
print(t["tests"], t["failures"], t["errors"], t["skipped"])
EOF
)"
if [[ "$counts" == missing ]]; then
    say "pytest exit $rc; no report: the tests did not run (stage ${elapsed} s)"
    [[ $rc -eq 0 ]] && rc=1
    exit "$rc"
fi
read -r tests failures errors skipped <<<"$counts"
passed=$(( tests - failures - errors - skipped ))

if [[ "$MODE" == vm && -f "$OUT/times" ]]; then
    # shellcheck disable=SC1091
    source "$OUT/times"
    # shellcheck disable=SC2154  # set by the sourced file
    say "VM: ${total} s in all: boot/shutdown ${boot_overhead} s (vcan0 up at ${vcan_ready} s kernel uptime), tests ${cmd} s"
fi
say "vcan stage on $where took ${elapsed} s"

problems=()
if [[ $rc -eq 5 ]]; then
    problems+=("pytest exit 5 (no tests collected)")
elif [[ $rc -ne 0 ]]; then
    problems+=("pytest exit $rc")
fi
[[ $tests -gt 0 ]] || problems+=("no vcan test ran")
[[ $skipped -eq 0 ]] || problems+=("$skipped vcan test(s) skipped: none may be skipped here")
[[ $(( failures + errors )) -eq 0 ]] || problems+=("$failures failed, $errors errors")
status=0
if [[ ${#problems[@]} -gt 0 ]]; then
    msg="${problems[0]}"
    for p in "${problems[@]:1}"; do msg+="; $p"; done
    say "FAILED: $msg"
    status=1
else
    say "OK: all ${passed} vcan tests passed on a real $CH"
fi
# last line, in the plain form CI reads
echo "vcan: ${passed} passed, $(( failures + errors )) failed, ${skipped} skipped"
exit "$status"
