"""ROS-free core of the CAN bridge: python-can, cantools and NumPy only, no rclpy."""
