#!/usr/bin/env bash
# The vcan test set: real SocketCAN (vcan0) in a throw-away QEMU VM.
#
#   tests/vcan/run_vcan_tests.sh [PYTEST_ARGS...]      (make test-vcan)
#
# 1. installs the Debian packages the VM needs if any is missing
#    (install_vm_packages.sh; sudo when not root);
# 2. boots a VM once as a smoke check (and prints the boot time);
# 3. runs the runner's own tests on the host (they boot VMs);
# 4. runs every other test of tests/vcan inside ONE VM, with vcan0 up.
# Exit status: 0 when both pytest runs pass, else non-zero.
#
# VCAN_OPTIONAL=1 (make test): when this machine cannot run the VM (packages
# missing and not installable, or the smoke boot fails) print one line
# `vcan tests SKIPPED: <reason>` and exit 0.  Without it, and always under
# CI=true, that is a failure.
# Run from anywhere; expects the project environment (tools/in_env).
set -uo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$(cd "$here/../.." && pwd)"
cd "$root" || exit 1
optional="${VCAN_OPTIONAL:-0}"
# CI must not pass without the set: there, not being able to run it is a failure.
[ "${CI:-}" = true ] && optional=0
guest_timeout_s="${VCAN_GUEST_TIMEOUT_S:-1500}"
# Two vCPUs for the set: bridge, emulator, gait and pytest are busy processes.
guest_cpus="${VCAN_GUEST_CPUS:-2}"
python="$(command -v python3 || command -v python)"

cannot_run() {
    if [ "$optional" = 1 ]; then
        echo "vcan tests SKIPPED: $1"
        exit 0
    fi
    echo "vcan tests FAILED: cannot run the VM: $1" >&2
    exit 1
}

if ! "$here/install_vm_packages.sh"; then
    cannot_run "the VM's Debian packages are missing and could not be installed"
fi

elapsed_ms() { echo $(( ($(date +%s%N) - $1) / 1000000 )); }

start=$(date +%s%N)
"$python" "$here/vm_run.py" --timeout 120 -- sh -c 'ip link show vcan0 >/dev/null'
smoke=$?
if [ "$smoke" -ne 0 ]; then
    cannot_run "the smoke boot failed (vm_run.py exit $smoke)"
fi
echo "vcan VM: boot, vcan0 check and power-off in $(elapsed_ms "$start") ms"

# Read-mostly trees served from the guest's cached root share (3x faster imports).
cached=()
for sub in .venv ros2_ws/build ros2_ws/install; do
    [ -d "$sub" ] && cached+=(--cached "$sub")
done

export SNAKE_VCAN_SESSION=1
status=0
echo "== vcan set, host side (the VM runner) =="
"$python" -m pytest -p no:cacheprovider tests/vcan "$@" || status=1

# VCAN_SET=runner: the runner's tests only (about 1 min: they boot VMs and send
# every DBC frame through the kernel's vcan0 with python-can socketcan, candump and
# cansend); the default, `full`, adds the stack and back-to-back tests in the VM.
if [ "${VCAN_SET:-full}" = runner ]; then
    echo "vcan set: runner tests only (VCAN_SET=runner)"
    exit "$status"
fi

echo "== vcan set, inside the VM =="
start=$(date +%s%N)
"$python" "$here/vm_run.py" --timeout "$guest_timeout_s" --cpus "$guest_cpus" "${cached[@]}" -- \
    "$python" -m pytest -p no:cacheprovider --durations=15 tests/vcan "$@" || status=1
echo "vcan VM set: $(( $(elapsed_ms "$start") / 1000 )) s including boot"
exit "$status"
