#!/usr/bin/env bash
# The project's test command: lint, types, architecture contracts, the docs build, the test
# suite, and the SocketCAN (vcan0) tests (inside a VM when this kernel has no CAN; see
# scripts/vcan-vm.sh).
#   bash scripts/test.sh            everything
#   bash scripts/test.sh --no-vcan  skip the vcan stage (quick local run)
#   HIL_TEST_WORKERS=1 bash scripts/test.sh   the host tests in one process (default: 2 workers)
set -uo pipefail
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$repo"
# .ci/run has just installed from scratch: no second pip pass over the same requirements
[[ "${HIL_CI_INSTALLED:-}" == 1 ]] || bash scripts/setup.sh || exit 1
py=.venv/bin/python
status=0
# each stage's wall time, printed at the end (CI must stay under 20 minutes on 2 cores)
stage_names=(); stage_secs=(); stage_t0=$(date +%s); stage_now=""
step() {
    local t; t=$(date +%s)
    if [[ -n "$stage_now" ]]; then stage_names+=("$stage_now"); stage_secs+=($(( t - stage_t0 ))); fi
    stage_now="$1"; stage_t0=$t
    echo; echo "== $*"
}
stage_times() {
    local t; t=$(date +%s)
    [[ -n "$stage_now" ]] && { stage_names+=("$stage_now"); stage_secs+=($(( t - stage_t0 ))); }
    echo; echo "== stage times (s)"
    local i
    for i in "${!stage_names[@]}"; do printf '%6d  %s\n' "${stage_secs[$i]}" "${stage_names[$i]}"; done
}

# The compiled kernels (numba) of a fresh clone are not cached yet: the first test of each
# pytest worker that runs one would compile it, both workers the same ones at once (~50 s of
# CPU each). One process compiles them here instead, in the background on one core while
# the lint and docs stages (one core most of the time; the docs import with HIL_JIT=0) run,
# and the tests load them from the on-disk cache. A kernel it misses is compiled where it
# is first used, as before; the stage's time is printed before the pytest stage.
warm_dir="$(mktemp -d "${TMPDIR:-/tmp}/hil-jit-warm.XXXXXX")"
jit_warm() {
    local t0 cfg rc=0; t0=$(date +%s)
    for cfg in bench_configs/*.toml; do
        "$py" -m hil.cli.main simulate "$cfg" --duration 0.002 --no-progress \
            --out "$warm_dir/$(basename "$cfg" .toml)" >/dev/null 2>&1 || rc=1
    done
    "$py" -m hil.cli.main bench bench_configs/paper_mpc_position_designed.toml --mode lockstep \
        --duration 0.002 --no-progress --no-plots --out "$warm_dir/bench" >/dev/null 2>&1 || rc=1
    echo "jit warm-up: kernels compiled into the cache in $(( $(date +%s) - t0 )) s (exit $rc)"
}
jit_warm > "$warm_dir/log" 2>&1 &
warm_pid=$!

step "ruff"
.venv/bin/ruff check . || status=1
step "mypy (strict)"
.venv/bin/mypy || status=1
step "import-linter (layers one way, core stays pure)"
.venv/bin/lint-imports || status=1
step "docs (Sphinx -W, doctests of the pages and the docstrings)"
bash scripts/docs.sh || status=1
pytest_pass() {  # pytest ARGS...: exit 5 (no test collected) is a failure too
    "$py" -m pytest -p no:cacheprovider "$@"
    local rc=$?
    if [[ $rc -eq 5 ]]; then
        echo "pytest collected no tests: that is a failure" >&2
        status=1
    elif [[ $rc -ne 0 ]]; then
        status=1
    fi
}
# The host tests on both cores (pytest-xdist; a file's tests stay on one worker, so its
# module and session fixtures run once), then the `serial` ones (real time: wall-clock
# deadlines, pacing, watchdogs; tests/conftest.py says which) alone, one at a time.
# HIL_TEST_WORKERS=1: one process, as before (default 2, the machine's cores).
workers="${HIL_TEST_WORKERS:-2}"
[[ "$workers" =~ ^[1-9][0-9]*$ ]] || { echo "HIL_TEST_WORKERS must be a positive integer" >&2; exit 2; }
xdist=(); [[ "$workers" -gt 1 ]] && xdist=(-n "$workers" --dist loadfile)
step "jit warm-up (what is left of it)"
# its failures do not matter here (a test that needs the kernel fails on its own)
wait "$warm_pid" || true
cat "$warm_dir/log"; rm -rf "$warm_dir"
step "pytest on $workers worker(s) (all but vcan and serial)"
pytest_pass -m "not vcan and not serial" "${xdist[@]}" --durations=30
step "pytest serial (real time, one test at a time)"
pytest_pass -m "not vcan and serial" --durations=10
step "examples/ with the pytest plugin: offline and lockstep, JUnit XML with artefact links"
ex_tmp="$(mktemp -d "${TMPDIR:-/tmp}/hil-examples.XXXXXX")"
for mode in offline lockstep; do
    "$py" -m pytest examples -p no:cacheprovider -q --hil-mode "$mode" \
        --junitxml="$ex_tmp/$mode.xml" --hil-artifacts "$ex_tmp/art-$mode" || status=1
    # >= 3 test cases ran and passed, and each links its run's artefacts (record_property)
    "$py" - "$ex_tmp/$mode.xml" "$mode" <<'EOF_JUNIT' || status=1
import sys, xml.etree.ElementTree as ET
from pathlib import Path
root = ET.parse(sys.argv[1]).getroot()
cases = list(root.iter("testcase"))
ran = [c for c in cases if c.find("skipped") is None]
bad = [c.get("name") for c in ran if c.find("failure") is not None or c.find("error") is not None]
unlinked = [c.get("name") for c in ran
            if not any(p.get("name", "").startswith("hil_artifacts_") and Path(p.get("value", "")).is_dir()
                       for p in c.iter("property"))]
print(f"examples ({sys.argv[2]}): {len(ran)} test cases ran, {len(bad)} failed, "
      f"{len(ran) - len(unlinked)} with artefact links")
sys.exit(0 if len(ran) >= 3 and not bad and not unlinked else 1)
EOF_JUNIT
done
rm -rf "$ex_tmp"
if [[ "${1:-}" != "--no-vcan" ]]; then
    step "vcan stage (SocketCAN vcan0)"
    if [[ -f .ci/vm-stage.sh ]]; then
        bash .ci/vm-stage.sh || status=1
    else
        echo "no .ci/vm-stage.sh: vcan stage missing" >&2
        status=1
    fi
fi
stage_times
echo
if [[ $status -eq 0 ]]; then echo "test.sh: all stages passed"; else echo "test.sh: FAILED" >&2; fi
exit $status
