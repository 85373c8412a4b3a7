# Layered over gait.yaml in the hardware stack.  The robot starts straight and
# still: the operator enables the modules (/bridge_node/enable), then the
# wave (/gait_node/enable), which ramps in over ramp_time_s.
gait_node:
  ros__parameters:
    autostart: false
