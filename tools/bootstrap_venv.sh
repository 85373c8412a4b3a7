#!/usr/bin/env bash
# Create .venv with the system Python 3 (3.10-3.14; the ROS wheels are cp310-cp314,
# x86_64).  On a fresh Debian, `python3 -m venv` needs the python3-venv package:
# install it with apt when it is missing (sudo when not root).
set -euo pipefail
PYTHON=${1:-python3}
VENV=${2:-.venv}
if [ -x "$VENV/bin/python" ]; then
    exit 0
fi
if ! "$PYTHON" -c 'import ensurepip, venv' 2>/dev/null; then
    echo "bootstrap: $PYTHON lacks venv/ensurepip; installing python3-venv with apt"
    SUDO=()
    [ "$(id -u)" -ne 0 ] && SUDO=(sudo)
    export DEBIAN_FRONTEND=noninteractive
    "${SUDO[@]}" apt-get update -qq
    "${SUDO[@]}" apt-get install -y -qq --no-install-recommends python3-venv
fi
"$PYTHON" -m venv "$VENV"
"$VENV/bin/python" -c 'import sys; assert sys.version_info >= (3, 10), sys.version' \
    || { echo "bootstrap: Python >= 3.10 required" >&2; exit 1; }
