# The single source of truth for the nine-module snake testbed.
# Every package reads this file through snake_description.load_description();
# the URDF in urdf/ is generated from it (tests fail if the two drift).
#
# Units: SI throughout (m, kg, kg*m^2, rad, rad/s, N*m, 1/s). Frames: REP-103,
# x forward (towards the head), y left, z up, yaw counter-clockwise positive.
# Indexing: links and joints count from the TAIL, starting at 1 as in the paper
# (joint_i connects link_i to link_{i+1}).
schema_version: 1
robot_name: snake9

environment:
  gravity: 9.80665         # m/s^2, standard g: Coulomb normal load, cost of transport

links:
  count: 9                 # nine modules = nine links, eight joints
  # Length joint-to-joint. The paper gives no L. 0.10 m is the pitch of a module
  # built around a 50-60 mm hobby/RMD-class servo with its bracket and skin, which
  # puts the 9-module body at 0.9 m, the usual size of lab lateral-undulation snakes.
  length: 0.10
  mass: 0.4                # kg per module (the paper's m)
  width: 0.05              # m, for inertia, collision and markers only
  # Inertia about the link's CM, z axis: a uniform box m*(L^2 + w^2)/12.
  # Checked against length/mass/width by the loader to 1 %.
  inertia_zz: 4.1667e-4

joints:
  # Tail to head; joint_i sits between link_i and link_{i+1}.
  names: [joint_1, joint_2, joint_3, joint_4, joint_5, joint_6, joint_7, joint_8]
  position_limit: 1.5708   # rad, symmetric +/- (mechanical stop at 90 deg)
  velocity_limit: 6.0      # rad/s, servo no-load speed at the gear output
  torque_limit: 4.0        # N*m, servo continuous torque at the gear output
  # The mechanical stop at +-position_limit, as the simulator models it: a contact
  # spring-damper past the stop (snake_sim core/servo.py). 400 N*m/rad lets the
  # full servo torque press 10 mrad into it; the damping is critical for one link's
  # inertia (2*sqrt(400 * 4.17e-4) = 0.82), so contact neither rings nor bounces.
  stop_stiffness: 400.0    # N*m/rad
  stop_damping: 0.8        # N*m*s/rad

servo:
  # PD servo law of snake_sim's servo mode and the module emulator alike
  # (snake_description/servo_law.py):
  #   tau = clip(kp*(q_ref - q) + kd*(dq_ref - dq), lower(dq), upper(dq))
  # bounded by the torque-speed envelope of a geared DC motor (+-torque_limit
  # braking, torque_limit*(1 - |dq|/velocity_limit) driving).
  kp: 20.0                 # N*m/rad
  kd: 0.5                  # N*m*s/rad
  rotor_inertia: 0.0       # kg*m^2 reflected at the joint (0 = ignore)

can:
  # CAN node id of each of the nine modules, tail (link_1) to head (link_9).
  # Module k carries the servo of joint_k; the head module (link_9) has no
  # joint servo and reports status/heartbeat only.
  node_ids: [1, 2, 3, 4, 5, 6, 7, 8, 9]
  bitrate: 1000000         # bit/s, classic CAN

gait:
  # Linear velocity calibration for /cmd_vel steering in gait_mode manual
  # (gait_mode efficient uses the energy study's gait map instead):
  # forward speed = speed_per_omega * omega, turn rate = yaw_rate_per_gamma *
  # omega * gamma. Measured with `simulate --mode servo` (as the sim stack runs;
  # paper_efficient surface, the paper's efficient shape alpha 0.7, beta 0.8; net
  # speed over whole periods): 0.04051 m/s at 1.5 rad/s, 0.08027 m/s at 3 rad/s;
  # heading rate 0.1737 rad/s at omega 1.5 and 0.3423 rad/s at omega 3, gamma 0.1.
  # snake_sim/test/test_calibration.py re-simulates these points.
  speed_per_omega: 0.0269  # m/s per rad/s
  yaw_rate_per_gamma: 1.14 # (rad/s) per (rad/s * rad)
  max_omega: 4.0           # rad/s
  amplitude_rate: 0.5      # rad/s, slew limit of alpha, beta and gamma changes
  ramp_time: 2.0           # s, start-from-straight / stop-to-straight ramp

surfaces:
  # Viscous friction per unit mass (the paper's Eq. 9): C_T tangential,
  # C_N normal, in 1/s. mu_t/mu_n: Coulomb coefficients (dimensionless) for
  # the dry-friction option.
  default: paper_efficient
  paper_efficient:         # the paper's Section 3 / Table 2 surface, C_T/C_N = 0.1
    c_t: 1.0
    c_n: 10.0
    mu_t: 0.1
    mu_n: 1.0
  paper_fig3:              # the paper's Fig. 3 scenario
    c_t: 12.0
    c_n: 20.0
    mu_t: 0.3
    mu_n: 0.5
  isotropic:               # no anisotropy: no net propulsion (a test case)
    c_t: 5.0
    c_n: 5.0
    mu_t: 0.4
    mu_n: 0.4
  low_ratio:               # C_T/C_N = 0.01 (skates or wheels-like skin)
    c_t: 0.2
    c_n: 20.0
    mu_t: 0.02
    mu_n: 2.0
