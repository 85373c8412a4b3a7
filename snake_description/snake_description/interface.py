"""The ROS interface shared by ``snake_sim``'s sim_node and ``snake_hw_bridge``'s
bridge_node, written down once so the two cannot drift.

Both nodes take the same input and give the same output, so the gait node,
the energy monitor, the recorder and the report run unchanged against the
simulator or the robot.

=========================================================  ===========================================
Name                                                       Type / meaning
=========================================================  ===========================================
``/joint_trajectory_controller/joint_trajectory`` (in)     ``trajectory_msgs/JointTrajectory``; joint
                                                           names from the description; sampled at the
                                                           node's control rate, cubic Hermite between
                                                           points with velocities, else linear;
                                                           reliable, depth 100; stale after
                                                           ``command_timeout_s`` -> hold pose.
``/joint_states`` (out)                                    ``sensor_msgs/JointState``: position (rad)
                                                           at the stamp; velocity (rad/s) and effort
                                                           = joint torque (N*m) means over the
                                                           interval since the previous message
                                                           (:mod:`.interval_means`); names tail to
                                                           head.
``/diagnostics`` (out)                                     ``diagnostic_msgs/DiagnosticArray``
``~/emergency_stop`` (service)                             ``std_srvs/Trigger``: stop at once, latch
                                                           until ``~/enable`` true.
``~/enable`` (service)                                     ``std_srvs/SetBool``
``/odom`` (sim only)                                       ``nav_msgs/Odometry``: COM pose and twist,
                                                           frame ``odom``, child ``base_link``.
``/odom/model`` (terrain_estimator)                        ``nav_msgs/Odometry`` as ``/odom``: the
                                                           base motion the model predicts from the
                                                           joints on the estimated ground.
``/snake_markers`` (sim only)                              ``visualization_msgs/MarkerArray``
``/cmd_vel`` (gait node in)                                ``geometry_msgs/Twist``
=========================================================  ===========================================
"""

TRAJECTORY_TOPIC = '/joint_trajectory_controller/joint_trajectory'
JOINT_STATES_TOPIC = '/joint_states'
DIAGNOSTICS_TOPIC = '/diagnostics'
ODOM_TOPIC = '/odom'
# The model odometry (terrain_estimator: the base motion the model predicts from the
# joints on the estimated ground), for a robot without motion capture.
MODEL_ODOM_TOPIC = '/odom/model'
# The terrain estimator's estimate (std_msgs/Float64MultiArray, one row, columns
# TERRAIN_FRICTION_LAYOUT: 1/s, 1/s, -, -, -; layout.dim[0].label is the columns joined
# by commas) under its node name, after each fit; gait_node's efficient mode follows it.
TERRAIN_NODE = 'terrain_estimator'
TERRAIN_FRICTION_LAYOUT = ('c_t', 'c_n', 'c_t_relative_std', 'c_n_relative_std', 'r_squared')
# The same topic when the estimator runs with friction:=coulomb (dimensionless mu's).
TERRAIN_COULOMB_LAYOUT = ('mu_t', 'mu_n', 'mu_t_relative_std', 'mu_n_relative_std', 'r_squared')
TERRAIN_FRICTION_TOPIC = f'/{TERRAIN_NODE}/friction'
MARKERS_TOPIC = '/snake_markers'
CMD_VEL_TOPIC = '/cmd_vel'
EMERGENCY_STOP_SERVICE = '~/emergency_stop'
ENABLE_SERVICE = '~/enable'
ODOM_FRAME = 'odom'
BASE_FRAME = 'base_link'

# The energy monitor's figures (std_msgs/Float64 each; power_per_joint is a
# std_msgs/Float64MultiArray, W, tail to head) under its node name.
ENERGY_MONITOR_NODE = 'energy_monitor'
ENERGY_FIGURE_NAMES = ('power_in', 'power_in_peak', 'work_positive', 'work_negative', 'speed',
                       'heading_rate', 'cost_of_transport', 'tow_efficiency', 'period_s',
                       'energy_total', 'power_instant', 'power_per_joint', 'arc_speed',
                       'turning_radius')
ENERGY_TOPICS = tuple(f'/{ENERGY_MONITOR_NODE}/{name}' for name in ENERGY_FIGURE_NAMES)

# The gait tuner's results under its node name (std_msgs/Float64MultiArray, latched):
# one row per trial, columns TUNER_TRIAL_LAYOUT (rad, rad, rad, rad/s, W, m/s, -), the
# second layout dimension's label is the columns joined by commas. ``history`` holds
# every trial so far, ``best`` the best one.
TUNER_NODE = 'gait_tuner'
TUNER_TRIAL_LAYOUT = ('alpha', 'beta', 'gamma', 'omega', 'power_in', 'speed', 'cost')
TUNER_HISTORY_TOPIC = f'/{TUNER_NODE}/history'
TUNER_BEST_TOPIC = f'/{TUNER_NODE}/best'
TUNER_TOPICS = (TUNER_HISTORY_TOPIC, TUNER_BEST_TOPIC)
