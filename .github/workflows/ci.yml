# CI for GitHub Actions: install, the host tests, then the vcan tests on a real vcan0.
#
# GitHub's hosted runners have no vcan module loaded (and their container jobs no CAN at all),
# so the `vm` job does what this project's own CI does: it boots a stock Debian kernel under qemu
# software emulation with virtme-ng (scripts/vcan-vm.sh) and runs `pytest -m vcan` there, where
# no test may be skipped (.ci/vm-stage.sh). It runs in a Debian container so that apt-get brings
# the same qemu-system-x86, linux-image-amd64, busybox-static and can-utils as on a dev machine.
#
# The `host-vcan` job shows the other path, for runners whose kernel has vcan: load it, bring up
# vcan0 (scripts/vcan-up.sh) and run the same tests directly. The module comes from Ubuntu's
# linux-modules-extra for the runner's kernel, which is not always published in time: that job
# may fail without the `vm` job failing.
name: CI

on:
  push:
  pull_request:
  workflow_dispatch:

concurrency:
  group: ci-${{ github.ref }}
  cancel-in-progress: true

jobs:
  vm:
    name: install, host tests, vcan tests in a VM
    runs-on: ubuntu-latest
    timeout-minutes: 60
    container:
      image: python:3.11-bookworm   # Debian 12, root: apt-get works as on a dev machine
    env:
      CI: "true"
      PIP_DISABLE_PIP_VERSION_CHECK: "1"
    steps:
      - uses: actions/checkout@v4

      - name: System packages (qemu, Debian kernel, can-utils)
        run: |
          apt-get update -q
          DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends \
            qemu-system-x86 linux-image-amd64 busybox-static can-utils iproute2 kmod

      - name: Install the project (.venv)
        run: bash scripts/setup.sh --fresh

      - name: Host tests (lint, types, contracts, pytest -m "not vcan")
        run: bash scripts/test.sh --no-vcan

      - name: vcan tests on a real vcan0 inside a VM
        run: bash .ci/vm-stage.sh
        env:
          VCAN_VM_TIMEOUT: "1500"   # hosted runners are slower than the dev machines

  host-vcan:
    name: vcan tests on the runner's own kernel (when it has vcan)
    runs-on: ubuntu-latest
    timeout-minutes: 30
    continue-on-error: true
    steps:
      - uses: actions/checkout@v4

      - uses: actions/setup-python@v5
        with:
          python-version: "3.11"

      - name: vcan module and can-utils
        run: |
          sudo apt-get update -q
          sudo apt-get install -y -q "linux-modules-extra-$(uname -r)" can-utils

      - name: Bring up vcan0
        run: sudo bash scripts/vcan-up.sh vcan0

      - name: Install the project (.venv)
        run: bash scripts/setup.sh --fresh

      - name: vcan tests on the host's vcan0
        run: VM_STAGE_MODE=host bash .ci/vm-stage.sh
