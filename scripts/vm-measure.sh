#!/usr/bin/env bash
# Measure the CI VM: boot (a trivial command), and per-import times inside it.
#   bash scripts/vm-measure.sh
# Prints one line per measurement; all of it goes through scripts/vcan-vm.sh.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd -P)"

t0=$(date +%s.%N)
bash "$here/vcan-vm.sh" true
t1=$(date +%s.%N)
echo "boot + vcan0 + shutdown (vcan-vm.sh true): $(awk -v a="$t0" -v b="$t1" 'BEGIN{printf "%.1f", b-a}') s"

bash "$here/vcan-vm.sh" '
t() { local s e; s=$(date +%s.%N); python -c "$1" >/dev/null 2>&1 || echo "  ($1 failed)"; e=$(date +%s.%N);
      printf "inside the VM: python -c %-32s %6.1f s\n" "\"$1\"" "$(awk -v a="$s" -v b="$e" "BEGIN{print b-a}")"; }
t pass
t "import numpy"
t "import can"
t "import cantools"
t "import can, cantools, numpy"
t "import hil.link.codec"
nproc | sed "s/^/inside the VM: cpus /"
grep -m1 "model name" /proc/cpuinfo | sed "s/^/inside the VM: /"
'
