<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>snake_bringup</name>
  <version>0.1.0</version>
  <description>Launch files, parameter files and a plain-Python starter for the simulated and hardware snake stacks.</description>
  <maintainer email="maintainers@snake-robotics.invalid">Snake robotics maintainers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>snake_description</exec_depend>
  <exec_depend>snake_energy</exec_depend>
  <exec_depend>snake_gait</exec_depend>
  <exec_depend>snake_sim</exec_depend>
  <exec_depend>snake_hw_bridge</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
