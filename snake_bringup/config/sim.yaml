# sim_node (snake_sim) in the sim stack: servo-mode dynamics in real time on
# the paper's efficient-gait surface.  Model overrides (links, link_length,
# link_mass, c_t, c_n) stay 0 = the robot description's values.
sim_node:
  ros__parameters:
    physics_rate_hz: 1000.0     # Hz, fixed physics step
    publish_rate_hz: 100.0      # Hz, /joint_states and /odom (divides physics_rate_hz)
    markers_rate_hz: 10.0       # Hz (wall), /snake_markers
    diagnostics_rate_hz: 1.0    # Hz (wall)
    surface: paper_efficient    # C_T/C_N = 0.1; energy_monitor.yaml names the same
    friction: viscous
    real_time_factor: 1.0
    publish_clock: true         # /clock: the stack runs on sim time (use_sim_time, stacks.py)
    command_timeout_s: 0.5      # s without a trajectory -> hold pose
