# The snake stack in containers, on the robot computer or a workstation.
# Build and run from the repository root:
#   docker compose -f docker/compose.yaml --profile sim up --build
#   sudo tools/can_up.sh can0            # on the host, before the hardware set
#   docker compose -f docker/compose.yaml --profile hardware up
# Services set the node parameters through launch arguments only; the
# parameter files are snake_bringup/config/*.yaml (baked into the image).
# The sim service runs the workstation image (snake:jazzy); the hardware,
# loopback, emulator and report services the robot image (snake:jazzy-robot,
# the Dockerfile's robot target: no simulator package).
name: snake

x-snake: &snake
  image: snake:jazzy
  build:
    context: ..
    dockerfile: docker/Dockerfile
  # DDS discovery and SocketCAN both live on the host's network stack; host
  # IPC lets Fast DDS use shared memory with ROS processes outside.
  network_mode: host
  ipc: host
  environment:
    ROS_DOMAIN_ID: ${ROS_DOMAIN_ID:-0}
    # LOCALHOST keeps DDS on this machine; SUBNET to see the topics from the
    # workstation (docs/on_the_robot.md).
    ROS_AUTOMATIC_DISCOVERY_RANGE: ${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}
    SNAKE_BAG_DIR: /bags
  volumes:
    - ${SNAKE_BAG_DIR:-../bags}:/bags
  # A crashed robot stack is looked at, not restarted into motion.
  restart: "no"
  init: true
  stop_signal: SIGINT
  stop_grace_period: 15s

services:
  # -- sim set -----------------------------------------------------------
  sim:
    <<: *snake
    profiles: [sim]
    command: [ros2, launch, snake_bringup, sim.launch.py, "record:=${RECORD:-false}"]

  # On demand (run activates its profile): the energy report of a bag in /bags.
  #   docker compose -f docker/compose.yaml run --rm report /bags/<bag>
  report:
    <<: *snake
    image: snake:jazzy-robot
    build: {context: .., dockerfile: docker/Dockerfile, target: robot}
    profiles: [report]
    entrypoint: [/entrypoint.sh, ros2, run, snake_energy, report]
    command: [--help]

  # -- hardware set (can0 brought up on the host by tools/can_up.sh) -----
  hardware:
    <<: *snake
    image: snake:jazzy-robot
    build: {context: .., dockerfile: docker/Dockerfile, target: robot}
    profiles: [hardware]
    # SocketCAN: NET_RAW for the bridge's raw CAN sockets, NET_ADMIN so the
    # bus can be restarted after bus-off from inside (ip link set can0 ...).
    cap_add: [NET_ADMIN, NET_RAW]
    command: [ros2, launch, snake_bringup, hardware.launch.py,
              "interface:=socketcan", "channel:=${CAN_CHANNEL:-can0}",
              "record:=${RECORD:-false}"]

  # The hardware stack with no CAN at all: bridge and emulated modules in one
  # process on a python-can virtual bus (a bench check of gait, bridge, monitor).
  loopback:
    <<: *snake
    image: snake:jazzy-robot
    build: {context: .., dockerfile: docker/Dockerfile, target: robot}
    profiles: [loopback]
    command: [ros2, launch, snake_bringup, hardware.launch.py, "loopback:=true",
              "record:=${RECORD:-false}"]

  # Bench check without modules: CAN_CHANNEL=vcan0, tools/can_up.sh vcan0,
  # then the emulated nine modules answer the bridge (or, in one service,
  # hardware.launch.py emulator:=true channel:=vcan0).
  module_emulator:
    <<: *snake
    image: snake:jazzy-robot
    build: {context: .., dockerfile: docker/Dockerfile, target: robot}
    profiles: [emulator]
    cap_add: [NET_ADMIN, NET_RAW]
    command: [ros2, run, snake_hw_bridge, module_emulator, --ros-args,
              -p, interface:=socketcan, -p, "channel:=${CAN_CHANNEL:-vcan0}"]
