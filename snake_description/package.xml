<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>snake_description</name>
  <version>0.1.0</version>
  <description>The snake robot's single source of truth: geometry, masses, limits, CAN ids, surfaces, URDF.</description>
  <maintainer email="maintainers@snake-robotics.invalid">Snake robotics maintainers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <!-- conversions.py: the interface's message layouts (builtin_interfaces comes with rclpy) -->
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
