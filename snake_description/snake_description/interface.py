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
                                                           node's control rate, linear interpolation
                                                           between points; stale after
                                                           ``command_timeout_s`` -> hold pose.
``/joint_states`` (out)                                    ``sensor_msgs/JointState``: position (rad),
                                                           velocity (rad/s), effort = joint torque
                                                           (N*m), stamped, names tail to head.
``/diagnostics`` (out)                                     ``diagnostic_msgs/DiagnosticArray``
``~/emergency_stop`` (service)                             ``std_srvs/Trigger``: stop at once, latch
                                                           until ``~/enable`` true.
``~/enable`` (service)                                     ``std_srvs/SetBool``
``/odom`` (sim only)                                       ``nav_msgs/Odometry``: COM pose and twist,
                                                           frame ``odom``, child ``base_link``.
``/snake_markers`` (sim only)                              ``visualization_msgs/MarkerArray``
``/cmd_vel`` (gait node in)                                ``geometry_msgs/Twist``
=========================================================  ===========================================
"""

TRAJECTORY_TOPIC = '/joint_trajectory_controller/joint_trajectory'
JOINT_STATES_TOPIC = '/joint_states'
DIAGNOSTICS_TOPIC = '/diagnostics'
ODOM_TOPIC = '/odom'
MARKERS_TOPIC = '/snake_markers'
CMD_VEL_TOPIC = '/cmd_vel'
EMERGENCY_STOP_SERVICE = '~/emergency_stop'
ENABLE_SERVICE = '~/enable'
ODOM_FRAME = 'odom'
BASE_FRAME = 'base_link'
