# gait_node (snake_gait) in both stacks: the paper's most efficient gait
# (PAPER_EFFICIENT_GAIT, Table 2 surface C_T/C_N = 0.1).  Units: rad, rad/s, Hz, s.
gait_node:
  ros__parameters:
    shape_mode: alpha_beta_gamma
    alpha: 0.7          # rad, joints swing +/- 2*alpha (Eq. 1)
    beta: 0.8           # rad, phase lag between adjacent joints
    gamma: 0.0          # rad, offset: 0 crawls straight
    omega: 3.0          # rad/s, wave frequency
    rate_hz: 50.0       # trajectory messages per second
    horizon_s: 0.5      # s covered by one message: rides out a 0.5 s stall of this node
    horizon_points: 26  # 20 ms apart
    cmd_vel_timeout_s: 0.5
    autostart: true
