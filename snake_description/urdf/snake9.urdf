<?xml version="1.0"?>
<!-- Generated from snake_description/snake_description/config/snake.yaml by
     python -m snake_description.urdf; do not edit by hand. -->
<robot name="snake9">
  <link name="base_link" />
  <link name="link_1">
    <inertial>
      <origin xyz="0.05 0 0" rpy="0 0 0" />
      <mass value="0.4" />
      <inertia ixx="0.000166666667" ixy="0" ixz="0" iyy="0.000416666667" iyz="0" izz="0.00041667" />
    </inertial>
    <visual>
      <origin xyz="0.05 0 0" rpy="0 0 0" />
      <geometry>
        <box size="0.1 0.05 0.05" />
      </geometry>
    </visual>
    <collision>
      <origin xyz="0.05 0 0" rpy="0 0 0" />
      <geometry>
        <box size="0.1 0.05 0.05" />
      </geometry>
    </collision>
  </link>
  <link name="link_2">
    <inertial>
      <origin xyz="0.05 0 0" rpy="0 0 0" />
      <mass value="0.4" />
      <inertia ixx="0.000166666667" ixy="0" ixz="0" iyy="0.000416666667" iyz="0" izz="0.00041667" />
    </inertial>
    <visual>
      <origin xyz="0.05 0 0" rpy="0 0 0" />
      <geometry>
        <box size="0.1 0.05 0.05" />
      </geometry>
    </visual>
    <collision>
      <origin xyz="0.05 0 0" rpy="0 0 0" />
      <geometry>
        <box size="0.1 0.05 0.05" />
      </geometry>
    </collision>
  </link>
  <link name="link_3">
    <inertial>
      <origin xyz="0.05 0 0" rpy="0 0 0" />
      <mass value="0.4" />
      <inertia ixx="0.000166666667" ixy="0" ixz="0" iyy="0.000416666667" iyz="0" izz="0.00041667" />
    </inertial>
    <visual>
      <origin xyz="0.05 0 0" rpy="0 0 0" />
      <geometry>
        <box size="0.1 0.05 0.05" />
      </geometry>
    </visual>
    <collision>
      <origin xyz="0.05 0 0" rpy="0 0 0" />
      <geometry>
        <box size="0.1 0.05 0.05" />
      </geometry>
    </collision>
  </link>
  <link name="link_4">
    <inertial>
      <origin xyz="0.05 0 0" rpy="0 0 0" />
      <mass value="0.4" />
      <inertia ixx="0.000166666667" ixy="0" ixz="0" iyy="0.000416666667" iyz="0" izz="0.00041667" />
    </inertial>
    <visual>
      <origin xyz="0.05 0 0" rpy="0 0 0" />
      <geometry>
        <box size="0.1 0.05 0.05" />
      </geometry>
    </visual>
    <collision>
      <origin xyz="0.05 0 0" rpy="0 0 0" />
      <geometry>
        <box size="0.1 0.05 0.05" />
      </geometry>
    </collision>
  </link>
  <link name="link_5">
    <inertial>
      <origin xyz="0.05 0 0" rpy="0 0 0" />
      <mass value="0.4" />
      <inertia ixx="0.000166666667" ixy="0" ixz="0" iyy="0.000416666667" iyz="0" izz="0.00041667" />
    </inertial>
    <visual>
      <origin xyz="0.05 0 0" rpy="0 0 0" />
      <geometry>
        <box size="0.1 0.05 0.05" />
      </geometry>
    </visual>
    <collision>
      <origin xyz="0.05 0 0" rpy="0 0 0" />
      <geometry>
        <box size="0.1 0.05 0.05" />
      </geometry>
    </collision>
  </link>
  <link name="link_6">
    <inertial>
      <origin xyz="0.05 0 0" rpy="0 0 0" />
      <mass value="0.4" />
      <inertia ixx="0.000166666667" ixy="0" ixz="0" iyy="0.000416666667" iyz="0" izz="0.00041667" />
    </inertial>
    <visual>
      <origin xyz="0.05 0 0" rpy="0 0 0" />
      <geometry>
        <box size="0.1 0.05 0.05" />
      </geometry>
    </visual>
    <collision>
      <origin xyz="0.05 0 0" rpy="0 0 0" />
      <geometry>
        <box size="0.1 0.05 0.05" />
      </geometry>
    </collision>
  </link>
  <link name="link_7">
    <inertial>
      <origin xyz="0.05 0 0" rpy="0 0 0" />
      <mass value="0.4" />
      <inertia ixx="0.000166666667" ixy="0" ixz="0" iyy="0.000416666667" iyz="0" izz="0.00041667" />
    </inertial>
    <visual>
      <origin xyz="0.05 0 0" rpy="0 0 0" />
      <geometry>
        <box size="0.1 0.05 0.05" />
      </geometry>
    </visual>
    <collision>
      <origin xyz="0.05 0 0" rpy="0 0 0" />
      <geometry>
        <box size="0.1 0.05 0.05" />
      </geometry>
    </collision>
  </link>
  <link name="link_8">
    <inertial>
      <origin xyz="0.05 0 0" rpy="0 0 0" />
      <mass value="0.4" />
      <inertia ixx="0.000166666667" ixy="0" ixz="0" iyy="0.000416666667" iyz="0" izz="0.00041667" />
    </inertial>
    <visual>
      <origin xyz="0.05 0 0" rpy="0 0 0" />
      <geometry>
        <box size="0.1 0.05 0.05" />
      </geometry>
    </visual>
    <collision>
      <origin xyz="0.05 0 0" rpy="0 0 0" />
      <geometry>
        <box size="0.1 0.05 0.05" />
      </geometry>
    </collision>
  </link>
  <link name="link_9">
    <inertial>
      <origin xyz="0.05 0 0" rpy="0 0 0" />
      <mass value="0.4" />
      <inertia ixx="0.000166666667" ixy="0" ixz="0" iyy="0.000416666667" iyz="0" izz="0.00041667" />
    </inertial>
    <visual>
      <origin xyz="0.05 0 0" rpy="0 0 0" />
      <geometry>
        <box size="0.1 0.05 0.05" />
      </geometry>
    </visual>
    <collision>
      <origin xyz="0.05 0 0" rpy="0 0 0" />
      <geometry>
        <box size="0.1 0.05 0.05" />
      </geometry>
    </collision>
  </link>
  <joint name="base_joint" type="fixed">
    <parent link="base_link" />
    <child link="link_1" />
    <origin xyz="0 0 0" rpy="0 0 0" />
  </joint>
  <joint name="joint_1" type="revolute">
    <parent link="link_1" />
    <child link="link_2" />
    <origin xyz="0.1 0 0" rpy="0 0 0" />
    <axis xyz="0 0 1" />
    <limit lower="-1.5708" upper="1.5708" velocity="6" effort="4" />
  </joint>
  <joint name="joint_2" type="revolute">
    <parent link="link_2" />
    <child link="link_3" />
    <origin xyz="0.1 0 0" rpy="0 0 0" />
    <axis xyz="0 0 1" />
    <limit lower="-1.5708" upper="1.5708" velocity="6" effort="4" />
  </joint>
  <joint name="joint_3" type="revolute">
    <parent link="link_3" />
    <child link="link_4" />
    <origin xyz="0.1 0 0" rpy="0 0 0" />
    <axis xyz="0 0 1" />
    <limit lower="-1.5708" upper="1.5708" velocity="6" effort="4" />
  </joint>
  <joint name="joint_4" type="revolute">
    <parent link="link_4" />
    <child link="link_5" />
    <origin xyz="0.1 0 0" rpy="0 0 0" />
    <axis xyz="0 0 1" />
    <limit lower="-1.5708" upper="1.5708" velocity="6" effort="4" />
  </joint>
  <joint name="joint_5" type="revolute">
    <parent link="link_5" />
    <child link="link_6" />
    <origin xyz="0.1 0 0" rpy="0 0 0" />
    <axis xyz="0 0 1" />
    <limit lower="-1.5708" upper="1.5708" velocity="6" effort="4" />
  </joint>
  <joint name="joint_6" type="revolute">
    <parent link="link_6" />
    <child link="link_7" />
    <origin xyz="0.1 0 0" rpy="0 0 0" />
    <axis xyz="0 0 1" />
    <limit lower="-1.5708" upper="1.5708" velocity="6" effort="4" />
  </joint>
  <joint name="joint_7" type="revolute">
    <parent link="link_7" />
    <child link="link_8" />
    <origin xyz="0.1 0 0" rpy="0 0 0" />
    <axis xyz="0 0 1" />
    <limit lower="-1.5708" upper="1.5708" velocity="6" effort="4" />
  </joint>
  <joint name="joint_8" type="revolute">
    <parent link="link_8" />
    <child link="link_9" />
    <origin xyz="0.1 0 0" rpy="0 0 0" />
    <axis xyz="0 0 1" />
    <limit lower="-1.5708" upper="1.5708" velocity="6" effort="4" />
  </joint>
</robot>
