#!/usr/bin/env bash
# Run a command on a real SocketCAN vcan0 inside a small VM, for kernels without CAN.
#
#   scripts/vcan-vm.sh 'pytest -m vcan -q'            # one argument: a bash command line
#   scripts/vcan-vm.sh python -c 'import can; ...'    # several arguments: argv, run as given
#
# The VM boots a stock Debian kernel (linux-image-amd64) under qemu *software* emulation (TCG,
# --disable-kvm) with virtme-ng, which shares the host's root filesystem read-only over 9p. Inside:
# `modprobe vcan`, `ip link add vcan0 type vcan`, `ip link set up vcan0`, then CMD runs as root with
# cwd = this repo (read-write), the project venv first on PATH and VIRTUAL_ENV set. CMD's stdout
# and stderr come back on this script's stdout and stderr; its exit status is this script's.
#
# Exit status: CMD's own (virtme-ng itself passes the guest command's status back through a
# virtio serial port; this script also records it in a file on a shared read-write directory, to
# tell "CMD failed" from "the VM never ran CMD"), or
#   124  the VM did not finish within VCAN_VM_TIMEOUT
#   125  the VM did not boot or never ran CMD (kernel panic, qemu error, ...): rerun with
#        VCAN_VM_VERBOSE=1 to see the kernel console
#   126  the VM booted but vcan0 could not be set up inside it
#   127  missing tools that could not be installed
#
# Installs what is missing, each from the registry it belongs to (needs root for apt-get):
#   apt-get: qemu-system-x86 (qemu-system-x86_64), linux-image-amd64 (kernel + vcan module),
#            busybox-static (virtme-ng's initramfs), can-utils (candump, for the tests),
#            iproute2 + kmod (ip, modprobe inside the guest: it runs the host's binaries)
#   pip:     virtme-ng into its own tool venv (see VCAN_VM_TOOLS), not into the project venv:
#            it is a host-side launcher, not a dependency of the bench, and the project venv is
#            recreated from pyproject.toml by setup/CI.
#
# Environment (all optional):
#   VCAN_VM_TIMEOUT  seconds for the whole VM run, boot included (default 1200)
#   VCAN_VM_CPUS     guest CPUs (default: host cores, at most 2: TCG uses one host thread per vCPU)
#   VCAN_VM_MEMORY   guest memory (default 4G; the host has 24 GiB)
#   VCAN_VM_KERNEL   kernel image (default: newest /boot/vmlinuz-* that ships vcan.ko)
#   VCAN_CHANNEL     interface created inside (default vcan0)
#   VCAN_VM_VENV     project venv put on the guest PATH (default $REPO/.venv; none if missing)
#   VCAN_VM_TOOLS    venv holding virtme-ng (default ${XDG_CACHE_HOME:-~/.cache}/pmsm-hil-bench/vng-venv)
#   VCAN_VM_RWDIRS   extra host directories the guest may write (space separated)
#   VCAN_VM_PASSENV  extra environment variable names copied into the guest (space separated);
#                    CI, PYTEST_ADDOPTS, HIL_* and VCAN_* are always copied
#   VCAN_VM_VERBOSE  1: show the kernel console and virtme-ng's own messages
#   VCAN_VM_NO_INSTALL  1: never install, fail with 127 when something is missing
#   VCAN_VM_CACHED_ROOT 0: run CMD on virtme-ng's own root (uncached 9p); default 1, see below
#
# Cached root. virtme-ng shares the host's root over 9p without a cache (its C virtiofsd
# fallback), and under TCG every stat and read is an emulated virtio round trip: `python -c
# pass` took 24 s, `import numpy` 52-95 s on a loaded host. So the host's / is exported a
# second time (read-only, its own 9p device) and mounted inside with cache=loose (the guest's
# page and dentry caches keep what one process read for the next), and CMD runs chrooted in
# it: the same paths, the repo and its venv read-only (bytecode is not written), /tmp (the
# tests' tmp_path, this script's and the caller's rw directories) as in the guest. The host's
# files do not change while the VM runs (the host stages ran before), so a cache that never
# revalidates is exact here.
set -euo pipefail

log() { printf '[vcan-vm] %s\n' "$*" >&2; }
die() { local rc="$1"; shift; log "ERROR: $*"; exit "$rc"; }

if [[ $# -eq 0 || "$1" == "-h" || "$1" == "--help" ]]; then
    sed -n '2,/^set -euo/p' "$0" | sed '$d; s/^# \{0,1\}//'
    [[ $# -eq 0 ]] && exit 2 || exit 0
fi
[[ "$1" == "--" ]] && shift
[[ $# -gt 0 ]] || die 2 "no command given"

REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd -P)"
TIMEOUT="${VCAN_VM_TIMEOUT:-1200}"
ncpu="$(nproc 2>/dev/null || echo 1)"
CPUS="${VCAN_VM_CPUS:-$(( ncpu < 2 ? ncpu : 2 ))}"
MEMORY="${VCAN_VM_MEMORY:-4G}"
CHANNEL="${VCAN_CHANNEL:-vcan0}"
VENV="${VCAN_VM_VENV:-$REPO/.venv}"
TOOLS="${VCAN_VM_TOOLS:-${XDG_CACHE_HOME:-$HOME/.cache}/pmsm-hil-bench/vng-venv}"
VERBOSE="${VCAN_VM_VERBOSE:-0}"
NO_INSTALL="${VCAN_VM_NO_INSTALL:-0}"
CACHED_ROOT="${VCAN_VM_CACHED_ROOT:-1}"

# ---------------------------------------------------------------- install what is missing
apt_install() {
    [[ "$NO_INSTALL" == 1 ]] && die 127 "missing: $* (VCAN_VM_NO_INSTALL=1)"
    command -v apt-get >/dev/null || die 127 "missing: $* and no apt-get here; install them by hand"
    local sudo=()
    if [[ "$(id -u)" -ne 0 ]]; then
        command -v sudo >/dev/null || die 127 "missing: $*; apt-get needs root"
        sudo=(sudo -n)
    fi
    log "installing (apt-get): $*"
    local out; out="$(mktemp)"
    # update only when the lists are missing or older than a day, or the first install fails
    if [[ -z "$(find /var/lib/apt/lists -maxdepth 1 -name '*Packages*' -mtime -1 2>/dev/null | head -1)" ]]; then
        "${sudo[@]}" apt-get update -q >"$out" 2>&1 || { cat "$out" >&2; rm -f "$out"; die 127 "apt-get update failed"; }
    fi
    if ! DEBIAN_FRONTEND=noninteractive "${sudo[@]}" apt-get install -y -q --no-install-recommends "$@" >"$out" 2>&1; then
        "${sudo[@]}" apt-get update -q >"$out" 2>&1 || true
        DEBIAN_FRONTEND=noninteractive "${sudo[@]}" apt-get install -y -q --no-install-recommends "$@" >"$out" 2>&1 \
            || { tail -30 "$out" >&2; rm -f "$out"; die 127 "apt-get install $* failed"; }
    fi
    rm -f "$out"
}

# a kernel image whose modules (with vcan) are installed on the host: the guest loads them from
# the shared /lib/modules
kernel_has_vcan() {
    local ver="${1#*/vmlinuz-}"
    [[ -r "$1" ]] && compgen -G "/lib/modules/$ver/kernel/drivers/net/can/vcan.ko*" >/dev/null
}
find_kernel() {
    local k
    for k in $(ls -1 /boot/vmlinuz-* 2>/dev/null | sort -rV); do
        if kernel_has_vcan "$k"; then echo "$k"; return 0; fi
    done
    return 1
}

need_apt=()
command -v qemu-system-x86_64 >/dev/null || need_apt+=(qemu-system-x86)
command -v ip >/dev/null || need_apt+=(iproute2)
command -v modprobe >/dev/null || need_apt+=(kmod)
command -v candump >/dev/null || need_apt+=(can-utils)
# virtme-ng builds an initramfs (the Debian kernel needs modules for 9p) around a static busybox
if ! dpkg -s busybox-static >/dev/null 2>&1 && ! command -v busybox-static >/dev/null; then
    need_apt+=(busybox-static)
fi
if [[ -n "${VCAN_VM_KERNEL:-}" ]]; then
    KERNEL="$VCAN_VM_KERNEL"
    kernel_has_vcan "$KERNEL" || die 127 "VCAN_VM_KERNEL=$KERNEL is unreadable or has no vcan.ko under /lib/modules"
else
    KERNEL="$(find_kernel || true)"
    [[ -n "$KERNEL" ]] || need_apt+=(linux-image-amd64)
fi
if [[ ${#need_apt[@]} -gt 0 ]]; then
    apt_install "${need_apt[@]}"
fi
if [[ -z "${KERNEL:-}" ]]; then
    KERNEL="$(find_kernel || true)"
    [[ -n "$KERNEL" ]] || die 127 "no /boot/vmlinuz-* with vcan.ko under /lib/modules after installing linux-image-amd64"
fi

if [[ ! -x "$TOOLS/bin/vng" ]]; then
    [[ "$NO_INSTALL" == 1 ]] && die 127 "virtme-ng missing in $TOOLS (VCAN_VM_NO_INSTALL=1)"
    log "installing (pip): virtme-ng into $TOOLS"
    py="$(command -v python3 || true)"
    [[ -n "$py" ]] || die 127 "python3 not found (needed for virtme-ng)"
    out="$(mktemp)"
    if ! { "$py" -m venv "$TOOLS" && "$TOOLS/bin/python" -m pip install -q --disable-pip-version-check "virtme-ng>=1.30"; } >"$out" 2>&1; then
        tail -30 "$out" >&2; rm -f "$out"; rm -rf "$TOOLS"
        die 127 "pip install virtme-ng failed"
    fi
    rm -f "$out"
fi

# ---------------------------------------------------------------- the guest script
WORK="$(mktemp -d "${TMPDIR:-/tmp}/vcan-vm.XXXXXX")"
cleanup() { rm -rf "$WORK"; }
trap cleanup EXIT

if [[ $# -eq 1 ]]; then
    CMDLINE="$1"
else
    CMDLINE="$(printf '%q ' "$@")"
fi

passenv="CI PYTEST_ADDOPTS ${VCAN_VM_PASSENV:-} $(compgen -e | grep -E '^(HIL|VCAN)_' | tr '\n' ' ' || true)"
{
    echo '#!/bin/bash'
    echo "# generated by scripts/vcan-vm.sh"
    echo 'echo "up $(cut -d" " -f1 /proc/uptime)" > "$0.phase"'
    for v in $passenv; do
        [[ "$v" =~ ^[A-Za-z_][A-Za-z0-9_]*$ ]] || continue
        [[ -n "${!v+x}" ]] && printf 'export %s=%q\n' "$v" "${!v}"
    done
    printf 'export VCAN_CHANNEL=%q HIL_IN_VM=1 HOME=/root LANG=C.UTF-8 PYTHONUNBUFFERED=1\n' "$CHANNEL"
    printf 'CH=%q REPO=%q VENV=%q CACHED_ROOT=%q\n' "$CHANNEL" "$REPO" "$VENV" "$CACHED_ROOT"
    cat <<'EOF'
if ! { modprobe vcan && { ip link show dev "$CH" >/dev/null 2>&1 || ip link add dev "$CH" type vcan; } \
        && ip link set up dev "$CH"; } >"$0.setup" 2>&1; then
    cat "$0.setup" >&2
    echo "setup-failed" > "$0.status"
    exit 126
fi
if [[ -x "$VENV/bin/python" ]]; then
    export VIRTUAL_ENV="$VENV" PATH="$VENV/bin:$PATH"
fi
export PATH="$PATH:/usr/local/bin"
cd "$REPO" || { echo "setup-failed" > "$0.status"; exit 126; }
# the host's / again, cached (see "Cached root" in scripts/vcan-vm.sh); CMD runs chrooted in it
R=/run/hil-cached-root
ROOT_CMD=()
if [[ "$CACHED_ROOT" == 1 ]]; then
    if mkdir -p "$R" \
        && mount -t 9p -o trans=virtio,version=9p2000.L,access=any,msize=512000,cache=loose,ro hilroot "$R" \
        && mount -t proc proc "$R/proc" && mount --rbind /sys "$R/sys" && mount --rbind /dev "$R/dev" \
        && mount -t tmpfs tmpfs "$R/run" && mount --rbind /tmp "$R/tmp"; then
        mkdir -p /tmp/vm-home/.cache
        cp -r /root/.cache/matplotlib /tmp/vm-home/.cache/ 2>/dev/null || true
        export HOME=/tmp/vm-home PYTHONDONTWRITEBYTECODE=1
        ROOT_CMD=(chroot "$R" /bin/bash -c 'cd "$1" && eval "$2"' bash "$REPO")
    else
        echo "[vcan-vm] warning: no cached root (mount of the hilroot 9p share failed): CMD runs on the uncached 9p root" >&2
    fi
fi
echo "cmd-start $(cut -d" " -f1 /proc/uptime)" >> "$0.phase"
EOF
    if [[ "$CACHED_ROOT" == 1 ]]; then
        # CMD as one string for the chrooted bash (or, without a cached root, this one)
        printf 'CMDLINE=%q\n' "$CMDLINE"
        printf '%s\n' 'if [[ ${#ROOT_CMD[@]} -gt 0 ]]; then "${ROOT_CMD[@]}" "$CMDLINE"; else ( eval "$CMDLINE" ); fi'
    else
        printf '%s\n' "( $CMDLINE )"
    fi
    cat <<'EOF'
rc=$?
echo "cmd-end $(cut -d" " -f1 /proc/uptime)" >> "$0.phase"
echo "$rc" > "$0.status"
exit "$rc"
EOF
} > "$WORK/guest.sh"
chmod +x "$WORK/guest.sh"

# ---------------------------------------------------------------- boot
vng_args=(--run "$KERNEL" --user root --disable-kvm --cpus "$CPUS" --memory "$MEMORY"
          --cwd "$REPO" --rwdir "$WORK" --rwdir "$REPO")
for d in ${VCAN_VM_RWDIRS:-}; do
    [[ -d "$d" ]] || die 2 "VCAN_VM_RWDIRS: $d is not a directory"
    vng_args+=(--rwdir "$(cd "$d" && pwd -P)")
done
[[ "$VERBOSE" == 1 ]] && vng_args+=(--verbose)
if [[ "$CACHED_ROOT" == 1 ]]; then  # last: vng passes --qemu-opts to qemu as they are
    vng_args+=("--qemu-opts=-fsdev local,id=hilroot,path=/,security_model=none,readonly=on,multidevs=remap -device virtio-9p-pci,fsdev=hilroot,mount_tag=hilroot")
fi

log "booting $(basename "$KERNEL") under qemu TCG (cpus=$CPUS mem=$MEMORY timeout=${TIMEOUT}s), $CHANNEL inside"
t0="$(date +%s.%N)"
set +e
# qemu reopens /proc/self/fd/1 and /proc/self/fd/2 for the guest's output: on a regular file that
# gives the guest its own offset at 0 and it overwrites what the caller wrote before and after.
# Pipes keep the output in order, whatever the caller redirects to.
{
    PATH="$TOOLS/bin:$PATH" timeout --kill-after=20 "$TIMEOUT" \
        "$TOOLS/bin/vng" "${vng_args[@]}" -- "bash $WORK/guest.sh" </dev/null 2>&1 1>&3 3>&- | cat >&2
    echo "${PIPESTATUS[0]}" > "$WORK/vng.rc"
} 3>&1 | cat
set -e
t1="$(date +%s.%N)"
vng_rc="$(cat "$WORK/vng.rc" 2>/dev/null || echo 255)"
total="$(awk -v a="$t0" -v b="$t1" 'BEGIN{printf "%.1f", b-a}')"

phase_up="$(awk '$1=="up"{print $2}' "$WORK/guest.sh.phase" 2>/dev/null || true)"
phase_cs="$(awk '$1=="cmd-start"{print $2}' "$WORK/guest.sh.phase" 2>/dev/null || true)"
phase_ce="$(awk '$1=="cmd-end"{print $2}' "$WORK/guest.sh.phase" 2>/dev/null || true)"
status="$(cat "$WORK/guest.sh.status" 2>/dev/null || true)"

if [[ -n "$phase_cs" && -n "$phase_ce" ]]; then
    cmd_s="$(awk -v a="$phase_cs" -v b="$phase_ce" 'BEGIN{printf "%.1f", b-a}')"
    log "VM finished in ${total}s: guest userspace up at ${phase_up}s kernel uptime, vcan ready at ${phase_cs}s, CMD ran ${cmd_s}s"
    boot_s="$(awk -v t="$total" -v c="$cmd_s" 'BEGIN{printf "%.1f", t-c}')"
    log "boot+shutdown overhead ${boot_s}s"
    # machine-readable for callers (vm-stage.sh)
    if [[ -n "${VCAN_VM_TIMES_FILE:-}" ]]; then
        printf 'total=%s\ncmd=%s\nboot_overhead=%s\nguest_up=%s\nvcan_ready=%s\n' \
            "$total" "$cmd_s" "$boot_s" "$phase_up" "$phase_cs" > "$VCAN_VM_TIMES_FILE"
    fi
fi

if [[ "$vng_rc" == 124 || "$vng_rc" == 137 ]] && [[ ! "$status" =~ ^[0-9]+$ ]]; then
    die 124 "VM timed out after ${TIMEOUT}s (VCAN_VM_TIMEOUT)${phase_cs:+; CMD had started}"
fi
if [[ "$status" == setup-failed ]]; then
    die 126 "the VM booted but could not set up $CHANNEL (modprobe vcan / ip link)"
fi
if [[ -z "$status" ]]; then
    if [[ -n "$phase_up" ]]; then
        die 125 "the VM booted but CMD did not complete (guest crashed?; virtme-ng exit $vng_rc)"
    fi
    die 125 "the VM did not boot or never ran the command (virtme-ng exit $vng_rc); rerun with VCAN_VM_VERBOSE=1"
fi
if [[ "$status" != "$vng_rc" ]]; then
    log "note: virtme-ng returned $vng_rc, the guest recorded $status; using the guest's"
fi
exit "$status"
