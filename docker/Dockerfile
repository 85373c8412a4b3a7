# syntax=docker/dockerfile:1
# The snake stack on a real ROS 2 Jazzy (Ubuntu 24.04): the robot computer
# (arm64) or a workstation (amd64).  ros:jazzy-ros-base is multi-arch, so
#   docker buildx build --platform linux/arm64 -f docker/Dockerfile -t snake:jazzy .
# builds the robot's image from the repository root (see docs/on_the_robot.md).
# The package lists below are kept equal to requirements.txt and the
# package.xml exec_depends by snake_bringup/test/test_bringup_docker.py.
#
# Two images from one file:
#   --target robot   the robot computer's: the hardware stack (bridge, module
#                    emulator, gait, energy monitor, recorder, report), without
#                    the simulator package (snake_sim);
#   (default)        the workstation's: the robot image plus snake_sim (sim
#                    stack, simulate, study, terrain estimator, HIL body).
FROM ros:jazzy-ros-base AS base

SHELL ["/bin/bash", "-o", "pipefail", "-c"]
ENV DEBIAN_FRONTEND=noninteractive

# ROS message packages and Python libraries from apt (the arm64 builds exist
# only there: the pip ROS wheels are x86_64-only).  Versions are not pinned:
# the ROS apt repository keeps only the latest build of each package, so a
# pin would break the build at the next sync.
# hadolint ignore=DL3008
RUN apt-get update && apt-get install -y --no-install-recommends \
        ros-jazzy-rclpy \
        ros-jazzy-rmw-fastrtps-cpp \
        ros-jazzy-launch \
        ros-jazzy-launch-ros \
        ros-jazzy-common-interfaces \
        ros-jazzy-diagnostic-msgs \
        ros-jazzy-geometry-msgs \
        ros-jazzy-nav-msgs \
        ros-jazzy-rosgraph-msgs \
        ros-jazzy-sensor-msgs \
        ros-jazzy-std-srvs \
        ros-jazzy-trajectory-msgs \
        ros-jazzy-visualization-msgs \
        python3-numpy \
        python3-scipy \
        python3-yaml \
        python3-matplotlib \
        python3-tqdm \
        python3-dask \
        python3-distributed \
        python3-colcon-common-extensions \
        python3-pip \
        python3-apsw \
        python3-lz4 \
        python3-ruamel.yaml \
        can-utils \
        iproute2 \
    && rm -rf /var/lib/apt/lists/*

# What Ubuntu 24.04 lacks or ships too old, pinned as in requirements.txt:
# cantools and rosbags are not packaged, and cantools 45 needs python-can
# >= 4.6 (noble's python3-can is older, so it is not installed from apt).
# Into the system Python (/usr/local, --break-system-packages) rather than a
# venv because colcon's console scripts run /usr/bin/python3; apt's files are
# not touched.  NumPy, SciPy and Matplotlib stay apt's (1.26, 1.11, 3.6): the
# ROS message extensions are built against noble's NumPy 1.x ABI.
RUN python3 -m pip install --no-cache-dir --break-system-packages \
        python-can==4.6.1 \
        cantools==45.1.0 \
        rosbags==0.11.9 \
    && python3 -c 'import numpy; assert numpy.__file__.startswith("/usr/lib/python3/"), numpy.__file__'

WORKDIR /ws
COPY --chmod=755 docker/entrypoint.sh /entrypoint.sh
COPY --chmod=755 docker/build_workspace.sh /usr/local/bin/build_workspace
ENTRYPOINT ["/entrypoint.sh"]

FROM base AS robot
COPY snake_description src/snake_description
COPY snake_energy src/snake_energy
COPY snake_gait src/snake_gait
COPY snake_hw_bridge src/snake_hw_bridge
COPY snake_bringup src/snake_bringup
# The hardware stack imports without the simulator (snake_hw_bridge never imports
# snake_sim; its dynamics body is a plug-in snake_sim registers).
RUN build_workspace 'import importlib.util as u, cantools, can, rosbags, rclpy, trajectory_msgs.msg, snake_bringup.stacks, snake_hw_bridge.bridge_node, snake_gait.gait_node, snake_energy.record; assert u.find_spec("snake_sim") is None'
CMD ["ros2", "launch", "snake_bringup", "hardware.launch.py"]

FROM robot AS workstation
COPY snake_sim src/snake_sim
RUN build_workspace 'import scipy, matplotlib, snake_sim.sim_node, snake_sim.emulator_body'
CMD ["ros2", "launch", "snake_bringup", "sim.launch.py"]
