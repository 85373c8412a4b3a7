# bridge_loopback (snake_hw_bridge) with hardware loopback:=true, layered over
# bridge.yaml: bridge_node and module_emulator in one process on a python-can
# virtual bus, no CAN hardware.  One Python process runs the bridge's control
# loop and the nine modules' firmware, so on a busy workstation it is late now
# and then: the watchdogs are looser than the robot's (bridge.yaml and the
# firmware's 0.1 s), the control rate half the robot's.
bridge_node:
  ros__parameters:
    control_rate_hz: 100.0       # Hz
    feedback_timeout_cycles: 100 # 1 s at 100 Hz without FEEDBACK -> module stale
    status_timeout_s: 1.5        # s without STATUS from the head module -> stale
module_emulator:
  ros__parameters:
    watchdog_timeout_s: 1.0      # s without a host heartbeat -> the module stops
