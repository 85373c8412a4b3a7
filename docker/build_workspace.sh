#!/bin/bash
# Builds the colcon workspace /ws/src holds and checks what it must import: the
# image stages (docker/Dockerfile) differ only in their packages and that check.
# Usage: build_workspace PYTHON_CODE
set -eo pipefail
# shellcheck disable=SC1091
source /opt/ros/jazzy/setup.bash
colcon build --event-handlers console_direct-
rm -rf build log
# shellcheck disable=SC1091
source install/setup.bash
python3 -c "$1"
