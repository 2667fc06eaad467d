#!/usr/bin/env bash
# Issue 30's quiet-machine measurements, in order, each output in runs/quiet-<date>/.
#
#   bash benchmarks/quiet_suite.sh              # the whole suite, ~33 min on a quiet machine
#   bash benchmarks/quiet_suite.sh --with-vm    # then the optional vcan0-in-the-VM step (+~20 min)
#   bash benchmarks/quiet_suite.sh --with-ab    # then optional A/B runs at 700 µs (+~5 min):
#                                               # busy-poll the whole period, no CPU placement
#   bash benchmarks/quiet_suite.sh --only 11    # the shipped config at its own time_scale, 3 runs
#                                               # (after setting it: hil bench exits 0, p50/echo)
#   bash benchmarks/quiet_suite.sh --only 05    # one step (by its number), e.g. a rerun
#   OUT=runs/mine bash benchmarks/quiet_suite.sh
#   bash benchmarks/quiet_suite.sh --smoke      # every step with tiny settings and no quiet
#                                               # gate (~6 min): proves the suite runs, no figure
#
# Run it alone on the machine (nothing else running: the benchmarks' quiet gate waits up to
# 5 minutes for every CPU to be >= 90 % idle, then refuses with exit 3, "machine busy: rerun").
# Each step prints its estimated wall time before it starts; the full paper cycle is 0.35 s
# simulated, so a run at time scale S takes ~0.35 x S s of wall time plus ~10 s of start-up.
# SUMMARY.txt lists each step's command, exit code and wall time (0 pass, 1 a target
# failed, 3 machine busy or transport failure).
set -uo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd -P)"
cd "$here"
py=".venv/bin/python"
with_vm=0
with_ab=0
smoke=0
only=""
while [ $# -gt 0 ]; do
    case "$1" in
        --with-vm) with_vm=1 ;;
        --with-ab) with_ab=1 ;;
        --smoke) smoke=1 ;;
        --only) only="${2:?--only needs a step number}"; shift ;;
        -h|--help) sed -n '2,20p' "$0"; exit 0 ;;
        *) echo "unknown option: $1 (see --help)" >&2; exit 2 ;;
    esac
    shift
done
out="${OUT:-runs/quiet-$(date -u +%Y-%m-%dT%H%MZ)}"
mkdir -p "$out"
export HIL_JIT_CACHE_DIR="${HIL_JIT_CACHE_DIR:-$HOME/.cache/hil-quiet-jit}"
summary="$out/SUMMARY.txt"
# --smoke: the same commands, cut short (a few ticks, one run, no gate); figures meaningless
rt=(--runs 3); cycle=(); probe=(); ct_s=30; st_s=20; pacer=(--rounds 3); soak=(--minutes 10)
if [ "$smoke" = 1 ]; then
    rt=(--runs 1 --no-quiet-check); cycle=(--duration 0.004); probe=(--probe-count 200)
    ct_s=3; st_s=3; pacer=(--rounds 1 --ticks 300 --no-quiet-check)
    soak=(--minutes 0.6 --no-quiet-check)
fi
{
    echo "quiet suite started $(date -u +%FT%TZ) on $(uname -n) ($(nproc) CPUs, $(uname -r))"
    echo "git $(git rev-parse --short HEAD 2>/dev/null || echo '?'); load $(cut -d' ' -f1-3 /proc/loadavg)"
} | tee -a "$summary"
if [ "$smoke" = 1 ]; then
    echo "SMOKE RUN (--smoke): NOT A QUIET-MACHINE FIGURE, nothing here is a measurement" |
        tee -a "$summary"
fi

step() {  # step NUMBER NAME ESTIMATE_S COMMAND...
    local n="$1" name="$2" est="$3"; shift 3
    if [ -n "$only" ] && [ "$only" != "$n" ]; then return 0; fi
    local file="$out/$n-$name.txt"
    echo
    echo "== step $n $name: estimated $((est / 60)) min $((est % 60)) s; output $file"
    echo "   $*"
    local t0=$SECONDS
    { echo "\$ $*"; echo "load before: $(cut -d' ' -f1-3 /proc/loadavg)"; } > "$file"
    "$@" 2>&1 | tee -a "$file"
    local rc=${PIPESTATUS[0]}
    echo "load after: $(cut -d' ' -f1-3 /proc/loadavg)" >> "$file"
    printf '%s %-22s exit %s  %4d s (estimated %d s)  %s\n' "$n" "$name" "$rc" \
        $((SECONDS - t0)) "$est" "$*" | tee -a "$summary"
}

stalls_both() {  # the stall watcher on every CPU at once, 20 s
    local pids=() c rc=0
    for c in $(seq 0 $(($(nproc) - 1))); do
        "$py" -m hil.timing.stalls --cpu "$c" --out "$out/02-stalls-cpu$c.txt" \
            --duration "$st_s" &
        pids+=($!)
    done
    for c in "${pids[@]}"; do wait "$c" || rc=$?; done
    return "$rc"
}

cyclic() {
    if ! command -v cyclictest >/dev/null; then
        echo "cyclictest not found: apt-get install rt-tests"; return 2
    fi
    echo "cyclictest -m -p 80 -i 1000 -D $ct_s -h 5000 -q --json=$out/01-cyclictest.json"
    cyclictest -m -p 80 -i 1000 -D "$ct_s" -h 5000 -q --json="$out/01-cyclictest.json"
}

# 1-2: the host itself (issue 30: cyclictest p99 35 µs, 0 stalls over 2 ms when quiet)
step 01 cyclictest 35 cyclic
step 02 stalls 25 stalls_both
# 3: the hub, full paper cycle, 3 runs: 0.35 x (160+100+80+64) = 141 s + 4 x 10 s start-up
#    + ~25 s gate and probe per run = ~210 s a run
step 03 hub 630 "$py" benchmarks/bench_realtime.py "${rt[@]}" --scales 160 100 80 64 \
    "${cycle[@]}" "${probe[@]}" --json "$out/03-hub.json"
# 4: udp_multicast in a private netns: 0.35 x (56+40+28) = 43 s + 30 s + 25 s = ~100 s a run
step 04 netns 300 "$py" benchmarks/bench_realtime.py --netns "${rt[@]}" --scales 56 40 28 \
    "${cycle[@]}" "${probe[@]}" --json "$out/04-netns.json"
# 5: 700 µs with its shipped config (latency p99 <= 0.8 x the period): ~45 s a run
step 05 netns-700us 135 "$py" benchmarks/bench_realtime.py --netns "${rt[@]}" --scales 28 \
    "${cycle[@]}" "${probe[@]}" --config bench_configs/paper_mpc_realtime_700us.toml --json "$out/05-netns-700us.json"
# 6: the pacer beside cyclictest at 700 µs and 1 ms: 3 rounds x 3 tools x 5000 ticks
step 06 pacer 100 "$py" benchmarks/bench_pacer.py --periods-us 700 1000 "${pacer[@]}" \
    --json "$out/06-pacer.json"
# 7: the soak, 10 minutes at the shipped period with the fault schedule
step 07 soak 640 "$py" benchmarks/bench_soak.py "${soak[@]}" --out "$out/07-soak-run"

# 8 (optional): vcan0 in the qemu VM (software emulation: ~10x slower; 0.05 s of the cycle)
if [ "$with_vm" = 1 ] || [ "$only" = 08 ]; then
    step 08 vm-vcan 1200 bash scripts/vcan-vm.sh \
        ".venv/bin/python benchmarks/bench_realtime.py --no-quiet-check --runs 1 \
         --scales 1600 1200 800 --duration 0.05 --probe-count 1000"
fi
# 9-10 (optional): what the placement and polling give at 700 µs (same config, one key each)
if [ "$with_ab" = 1 ] || [ "$only" = 09 ] || [ "$only" = 10 ]; then
    # the pacer polls the bus without sleeping for spin_us before each tick: 650 µs of a
    # 700 µs period covers the command's arrival (echo ~160-340 µs after the send)
    step 09 netns-700us-busypoll 135 "$py" benchmarks/bench_realtime.py --netns "${rt[@]}" \
        --scales 28 "${cycle[@]}" "${probe[@]}" --set spin_us=650 \
        --config bench_configs/paper_mpc_realtime_700us.toml --json "$out/09-busypoll.json"
    step 10 netns-700us-noplace 135 "$py" benchmarks/bench_realtime.py --netns "${rt[@]}" \
        --scales 28 "${cycle[@]}" "${probe[@]}" --set 'cpu_placement="none"' \
        --config bench_configs/paper_mpc_realtime_700us.toml --json "$out/10-noplace.json"
fi
# 11 (--only 11): paper_mpc_realtime.toml at the time_scale it ships, three runs in a row
if [ "$only" = 11 ]; then
    shipped=$("$py" -c 'import tomllib, sys; print(tomllib.load(open(sys.argv[1], "rb"))["timing"]["time_scale"])' \
        bench_configs/paper_mpc_realtime.toml)
    step 11 shipped $((3 * (${shipped%.*} * 35 / 100 + 35))) "$py" benchmarks/bench_realtime.py \
        "${rt[@]}" --scales "$shipped" "${cycle[@]}" "${probe[@]}" --json "$out/11-shipped.json"
fi
echo
echo "quiet suite ended $(date -u +%FT%TZ); load $(cut -d' ' -f1-3 /proc/loadavg)" | tee -a "$summary"
echo "outputs in $out (SUMMARY.txt)"
