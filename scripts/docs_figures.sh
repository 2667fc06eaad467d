#!/usr/bin/env bash
# Regenerate the figures under docs/figures/ (the README and the results pages show them):
#   fig3_id.png .. fig7_position_error.png   hil compare of the five paper configs (offline,
#                                             seed 1, full working cycle; deterministic)
#   recording_cantools_plot.png              a 0.05 s FOC lockstep bench's recording, plotted
#                                             by cantools on its simulated time axis
# Usage: bash scripts/docs_figures.sh
set -euo pipefail
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$repo"
hil=.venv/bin/hil
tmp="$(mktemp -d "${TMPDIR:-/tmp}/hil-docs-figures.XXXXXX")"
trap 'rm -rf "$tmp"' EXIT
"$hil" compare bench_configs/paper_mpc_position_si.toml bench_configs/paper_mpc_position_el.toml \
    bench_configs/paper_mpc_position_designed.toml bench_configs/paper_mpc_speed_p.toml \
    bench_configs/paper_foc.toml --out "$tmp/compare"
cp "$tmp"/compare/fig*.png docs/figures/
"$hil" bench bench_configs/paper_foc.toml --duration 0.05 --out "$tmp/foc" --log "$tmp/foc/bus.log" \
    --no-plots --no-progress
.venv/bin/cantools plot dbc/hil_pmsm.dbc '*Measurement.I_a' '*Measurement.I_b' - '*PwmCommand.Duty_a' \
    -o docs/figures/recording_cantools_plot.png < "$tmp/foc/bus.log"
echo "docs_figures: wrote $(ls docs/figures | wc -l) figures in docs/figures/"
