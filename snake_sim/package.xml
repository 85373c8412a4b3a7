<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>snake_sim</name>
  <version>0.1.0</version>
  <description>NumPy spatial-vector dynamics simulator of the planar snake, its ROS node, energy study, recorder and report.</description>
  <maintainer email="maintainers@snake-robotics.invalid">Snake robotics maintainers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>snake_description</exec_depend>
  <exec_depend>snake_energy</exec_depend>
  <exec_depend>snake_gait</exec_depend>
  <!-- the emulator body plug-in implements snake_hw_bridge's JointBody -->
  <exec_depend>snake_hw_bridge</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
