<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>snake_energy</name>
  <version>0.1.0</version>
  <description>The one definition of every energy and locomotion figure (speed, P_in, P_L, K_E, cost of transport, tow efficiency) and of the whole-period averaging window, shared by the simulator, the study, the live energy monitor and the bag report; the energy_monitor node, the bag recorder (record) and the report (report), the same for the simulated and the hardware stack.</description>
  <maintainer email="maintainers@snake-robotics.invalid">Snake robotics maintainers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>snake_description</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- rosbags (pip, pinned in requirements.txt): bag storage and recovery -->
  <test_depend>python3-pytest</test_depend>
  <!-- the tests also drive snake_sim and snake_gait (not declared: they depend on this) -->
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
