# energy_monitor (snake_gait) in both stacks: the same code path for the
# simulator and the robot.  On the robot, set surface (or c_t) to the floor's
# measured friction for a meaningful tow efficiency.
energy_monitor:
  ros__parameters:
    window_s: 10.0              # s averaged over (about 5 periods of omega = 3 rad/s)
    period_s: 0.0               # s, 0 = detect from the joint angles (omega may change)
    publish_rate_hz: 1.0        # Hz (wall)
    surface: paper_efficient    # as sim.yaml, for C_T in the tow efficiency
    c_t: 0.0                    # 1/s, 0 = the surface's
    total_mass: 0.0             # kg, 0 = the description's
