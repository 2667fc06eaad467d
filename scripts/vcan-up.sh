#!/usr/bin/env bash
# Bring up a virtual SocketCAN interface (default vcan0) on a machine whose kernel has vcan.
#
#   sudo scripts/vcan-up.sh            # vcan0
#   sudo scripts/vcan-up.sh vcan1      # another name (or VCAN_CHANNEL=vcan1)
#
# Idempotent: an existing, up interface is left as it is (exit 0). Exit codes:
#   0 up   1 usage / ip failed   2 not root   3 no vcan module / no CAN in this kernel
# On a kernel without CAN (this project's dev machines and CI) use scripts/vcan-vm.sh instead.
set -euo pipefail

name="${1:-${VCAN_CHANNEL:-vcan0}}"
if [[ ! "$name" =~ ^[A-Za-z0-9_.-]{1,15}$ ]]; then
    echo "vcan-up: invalid interface name '$name' (1-15 of [A-Za-z0-9_.-])" >&2
    exit 1
fi

is_up() { ip link show dev "$name" 2>/dev/null | head -1 | grep -q '[<,]UP[,>]'; }

if ip link show dev "$name" >/dev/null 2>&1; then
    kind="$(ip -d link show dev "$name" | sed -n 's/^ *\(vcan\|vxcan\|can\) .*/\1/p' | head -1)"
    if [[ "$kind" != "vcan" && "$kind" != "vxcan" && "$kind" != "can" ]]; then
        echo "vcan-up: '$name' exists but is not a CAN interface" >&2
        exit 1
    fi
    if is_up; then
        echo "vcan-up: $name already up"
        exit 0
    fi
fi

if [[ "$(id -u)" -ne 0 ]]; then
    echo "vcan-up: must run as root to load vcan and create $name (try: sudo $0 $name)" >&2
    exit 2
fi

if [[ ! -d /sys/module/vcan ]]; then
    if ! command -v modprobe >/dev/null 2>&1; then
        echo "vcan-up: modprobe not found (install kmod)" >&2
        exit 3
    fi
    if ! modprobe vcan 2>/tmp/vcan-up.$$.err; then
        echo "vcan-up: cannot load the vcan module for kernel $(uname -r):" >&2
        sed 's/^/  /' /tmp/vcan-up.$$.err >&2
        rm -f /tmp/vcan-up.$$.err
        echo "  This kernel has no (v)CAN support. On Debian/Ubuntu the module may be in" >&2
        echo "  linux-modules-extra-$(uname -r); otherwise run the tests in a VM: scripts/vcan-vm.sh" >&2
        exit 3
    fi
    rm -f /tmp/vcan-up.$$.err
fi

if ! ip link show dev "$name" >/dev/null 2>&1; then
    # a concurrent caller may win the race: then the link exists and that is fine
    ip link add dev "$name" type vcan 2>/dev/null || ip link show dev "$name" >/dev/null
fi
ip link set up dev "$name"

if ! is_up; then
    echo "vcan-up: $name did not come up" >&2
    exit 1
fi
echo "vcan-up: $name up"
