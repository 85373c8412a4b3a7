# bridge_node (snake_hw_bridge) in the hardware stack: the nine modules on can0.
# interface and channel are also hardware.launch.py arguments (same defaults).
# The CAN bitrate itself is set on the host by tools/can_up.sh.
bridge_node:
  ros__parameters:
    interface: socketcan
    channel: can0
    bitrate: 1000000            # bit/s, the description's can.bitrate
    control_rate_hz: 200.0      # Hz, setpoints + SYNC per second
    command_timeout_s: 0.5      # s without a trajectory -> hold pose
    disable_timeout_s: 2.0      # s without a trajectory -> disable the modules
    feedback_timeout_cycles: 10 # cycles without FEEDBACK -> module stale -> stop
    status_timeout_s: 0.5       # s without STATUS from the head module -> stale
    # On the robot the operator enables (/bridge_node/enable) with the body
    # straight; a trajectory alone never powers the servos.
    auto_enable: false
    rx_queue_size: 1024
    diagnostics_period_s: 0.5
