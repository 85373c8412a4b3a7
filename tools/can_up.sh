#!/usr/bin/env bash
# Bring up the snake's SocketCAN interface on the host (the robot computer),
# before starting the hardware stack natively or in docker (compose.yaml).
# Idempotent: an interface already up with the wanted settings is left alone.
set -euo pipefail

usage() {
    cat <<'EOF'
Usage: tools/can_up.sh [options] [INTERFACE]

Bring up INTERFACE (default can0) for the nine-module snake.

  canN    a real CAN adapter: classic CAN at --bitrate with automatic
          bus-off recovery after --restart-ms; the link is reconfigured
          only if its bitrate, restart-ms or state differ.
  vcanN   a virtual loopback bus (module vcan) for the module emulator;
          created if missing.

Options:
  --bitrate BPS       CAN bitrate in bit/s (default 1000000, the robot
                      description's can.bitrate)
  --restart-ms MS     bus-off auto-restart delay in ms (default 100)
  --txqueuelen N      transmit queue length in frames (default 128; the
                      kernel's 10 leaves little margin for the bridge's
                      5 frames per cycle plus heartbeats)
  --dry-run           print the ip commands instead of running them
  -h, --help          this text

Run as root (or with sudo). Check afterwards with:
  ip -details -statistics link show can0
  candump can0
EOF
}

bitrate_bps=1000000
restart_ms=100
txqueuelen=128
dry_run=0
interface=can0

while [ $# -gt 0 ]; do
    case "$1" in
        --bitrate) bitrate_bps="${2:?--bitrate needs a value}"; shift 2 ;;
        --restart-ms) restart_ms="${2:?--restart-ms needs a value}"; shift 2 ;;
        --txqueuelen) txqueuelen="${2:?--txqueuelen needs a value}"; shift 2 ;;
        --dry-run) dry_run=1; shift ;;
        -h|--help) usage; exit 0 ;;
        -*) echo "can_up.sh: unknown option $1" >&2; usage >&2; exit 2 ;;
        *) interface="$1"; shift ;;
    esac
done

for value in "$bitrate_bps" "$restart_ms" "$txqueuelen"; do
    case "$value" in
        ''|*[!0-9]*) echo "can_up.sh: '$value' is not a positive integer" >&2; exit 2 ;;
    esac
done

# Commands that change the system go through here, so --dry-run shows them.
run() {
    if [ "$dry_run" -eq 1 ]; then
        echo "$*"
    else
        "$@"
    fi
}

link_details() {
    ip -details link show dev "$interface" 2>/dev/null
}

# Whole-word match of an ip -details field in $details.
has() {
    grep -qE "(^|[[:space:]])$1([[:space:]]|$)" <<<"$details"
}

case "$interface" in
    vcan*)
        if ! link_details >/dev/null; then
            run modprobe vcan
            run ip link add dev "$interface" type vcan
        fi
        run ip link set dev "$interface" txqueuelen "$txqueuelen"
        run ip link set dev "$interface" up
        ;;
    can*)
        if ! details="$(link_details)"; then
            echo "can_up.sh: no interface $interface; is the CAN adapter plugged in and its" \
                 "driver loaded (gs_usb, peak_usb, mcp251x)? See: ip link show" >&2
            exit 1
        fi
        # Already configured: a second run must not bounce a bus the bridge is using.
        if grep -qE "<([^>]*,)?UP(,[^>]*)?>" <<<"$details" && has "bitrate $bitrate_bps" \
                && has "restart-ms $restart_ms" && has "qlen $txqueuelen"; then
            echo "$interface already up at $bitrate_bps bit/s, restart-ms $restart_ms"
            exit 0
        fi
        # The bitrate can only change while the link is down.
        run ip link set dev "$interface" down
        run ip link set dev "$interface" type can bitrate "$bitrate_bps" restart-ms "$restart_ms"
        run ip link set dev "$interface" txqueuelen "$txqueuelen"
        run ip link set dev "$interface" up
        ;;
    *)
        echo "can_up.sh: $interface is neither canN nor vcanN" >&2
        exit 2
        ;;
esac
[ "$dry_run" -eq 1 ] || echo "$interface up"
