# The project's CI on a hosted Linux runner: the same .ci/run as everywhere (the README's install
# and test commands), with the kernel's vcan module loaded and vcan0 up first, so that the CAN
# tests also run over SocketCAN (tests/conftest.py's can-vcan0 link kind, the demo over vcan0).
name: ci
on:
  push:
  pull_request:
jobs:
  test:
    runs-on: ubuntu-latest
    timeout-minutes: 60
    steps:
      - uses: actions/checkout@v4
      - uses: actions/setup-python@v5
        with:
          python-version: "3.11"
      - name: SocketCAN vcan0
        run: |
          sudo modprobe vcan || {
            sudo apt-get update
            sudo apt-get install -y "linux-modules-extra-$(uname -r)"
            sudo modprobe vcan
          }
          sudo ip link add dev vcan0 type vcan
          sudo ip link set up vcan0
          ip -details link show vcan0
      - name: .ci/run (the README's install-and-run and test commands)
        run: bash .ci/run
        env:
          CI: "true"
