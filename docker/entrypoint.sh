#!/usr/bin/env bash
# Source ROS 2 Jazzy and the snake workspace, then run the command
# (default: ros2 launch snake_bringup sim.launch.py).
set -e
# shellcheck disable=SC1091
source /opt/ros/jazzy/setup.bash
# shellcheck disable=SC1091
source /ws/install/setup.bash
exec "$@"
