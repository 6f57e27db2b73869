<?xml version="1.0"?>
<robot name="anymal_like">
  <link name="base">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="19"/>
      <inertia ixx="0.178758" ixy="0" ixz="0" iyy="0.508092" iyz="0" izz="0.560183"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="0.53 0.27 0.2"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="0.53 0.27 0.2"/></geometry>
    </collision>
  </link>
  <link name="LF_hip">
    <inertial>
      <origin xyz="0 0.03 0" rpy="0 0 0"/>
      <mass value="1.4"/>
      <inertia ixx="0.0004" ixy="0" ixz="0" iyy="0.0006" iyz="0" izz="0.0004"/>
    </inertial>
  </link>
  <link name="LF_thigh">
    <inertial>
      <origin xyz="0 0 -0.0875" rpy="0 0 0"/>
      <mass value="1.6"/>
      <inertia ixx="0.0169733" ixy="0" ixz="0" iyy="0.0169733" iyz="0" izz="0.00128"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.175" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.27"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 -0.175" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.27"/></geometry>
    </collision>
  </link>
  <link name="LF_shank">
    <inertial>
      <origin xyz="0 0 -0.175" rpy="0 0 0"/>
      <mass value="0.5"/>
      <inertia ixx="0.00521667" ixy="0" ixz="0" iyy="0.00521667" iyz="0" izz="0.000225"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.175" rpy="0 0 0"/>
      <geometry><cylinder radius="0.03" length="0.29"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 -0.175" rpy="0 0 0"/>
      <geometry><cylinder radius="0.03" length="0.29"/></geometry>
    </collision>
  </link>
  <link name="LF_foot">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.1"/>
      <inertia ixx="3.6e-05" ixy="0" ixz="0" iyy="3.6e-05" iyz="0" izz="3.6e-05"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.03"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.03"/></geometry>
    </collision>
  </link>
  <joint name="LF_HAA" type="revolute">
    <origin xyz="0.277 0.116 0" rpy="0 0 0"/>
    <parent link="base"/>
    <child link="LF_hip"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.72" upper="0.49" effort="80.0" velocity="7.5"/>
  </joint>
  <joint name="LF_HFE" type="revolute">
    <origin xyz="0 0.0635 0" rpy="0 0 0"/>
    <parent link="LF_hip"/>
    <child link="LF_thigh"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.9" upper="2.6" effort="80.0" velocity="7.5"/>
  </joint>
  <joint name="LF_KFE" type="revolute">
    <origin xyz="0 0 -0.35" rpy="0 0 0"/>
    <parent link="LF_thigh"/>
    <child link="LF_shank"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.7" upper="-0.3" effort="80.0" velocity="7.5"/>
  </joint>
  <joint name="LF_foot_fixed" type="fixed">
    <origin xyz="0 0 -0.35" rpy="0 0 0"/>
    <parent link="LF_shank"/>
    <child link="LF_foot"/>
  </joint>
  <link name="RF_hip">
    <inertial>
      <origin xyz="0 -0.03 0" rpy="0 0 0"/>
      <mass value="1.4"/>
      <inertia ixx="0.0004" ixy="0" ixz="0" iyy="0.0006" iyz="0" izz="0.0004"/>
    </inertial>
  </link>
  <link name="RF_thigh">
    <inertial>
      <origin xyz="0 0 -0.0875" rpy="0 0 0"/>
      <mass value="1.6"/>
      <inertia ixx="0.0169733" ixy="0" ixz="0" iyy="0.0169733" iyz="0" izz="0.00128"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.175" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.27"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 -0.175" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.27"/></geometry>
    </collision>
  </link>
  <link name="RF_shank">
    <inertial>
      <origin xyz="0 0 -0.175" rpy="0 0 0"/>
      <mass value="0.5"/>
      <inertia ixx="0.00521667" ixy="0" ixz="0" iyy="0.00521667" iyz="0" izz="0.000225"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.175" rpy="0 0 0"/>
      <geometry><cylinder radius="0.03" length="0.29"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 -0.175" rpy="0 0 0"/>
      <geometry><cylinder radius="0.03" length="0.29"/></geometry>
    </collision>
  </link>
  <link name="RF_foot">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.1"/>
      <inertia ixx="3.6e-05" ixy="0" ixz="0" iyy="3.6e-05" iyz="0" izz="3.6e-05"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.03"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.03"/></geometry>
    </collision>
  </link>
  <joint name="RF_HAA" type="revolute">
    <origin xyz="0.277 -0.116 0" rpy="0 0 0"/>
    <parent link="base"/>
    <child link="RF_hip"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.72" upper="0.49" effort="80.0" velocity="7.5"/>
  </joint>
  <joint name="RF_HFE" type="revolute">
    <origin xyz="0 -0.0635 0" rpy="0 0 0"/>
    <parent link="RF_hip"/>
    <child link="RF_thigh"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.9" upper="2.6" effort="80.0" velocity="7.5"/>
  </joint>
  <joint name="RF_KFE" type="revolute">
    <origin xyz="0 0 -0.35" rpy="0 0 0"/>
    <parent link="RF_thigh"/>
    <child link="RF_shank"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.7" upper="-0.3" effort="80.0" velocity="7.5"/>
  </joint>
  <joint name="RF_foot_fixed" type="fixed">
    <origin xyz="0 0 -0.35" rpy="0 0 0"/>
    <parent link="RF_shank"/>
    <child link="RF_foot"/>
  </joint>
  <link name="LH_hip">
    <inertial>
      <origin xyz="0 0.03 0" rpy="0 0 0"/>
      <mass value="1.4"/>
      <inertia ixx="0.0004" ixy="0" ixz="0" iyy="0.0006" iyz="0" izz="0.0004"/>
    </inertial>
  </link>
  <link name="LH_thigh">
    <inertial>
      <origin xyz="0 0 -0.0875" rpy="0 0 0"/>
      <mass value="1.6"/>
      <inertia ixx="0.0169733" ixy="0" ixz="0" iyy="0.0169733" iyz="0" izz="0.00128"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.175" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.27"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 -0.175" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.27"/></geometry>
    </collision>
  </link>
  <link name="LH_shank">
    <inertial>
      <origin xyz="0 0 -0.175" rpy="0 0 0"/>
      <mass value="0.5"/>
      <inertia ixx="0.00521667" ixy="0" ixz="0" iyy="0.00521667" iyz="0" izz="0.000225"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.175" rpy="0 0 0"/>
      <geometry><cylinder radius="0.03" length="0.29"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 -0.175" rpy="0 0 0"/>
      <geometry><cylinder radius="0.03" length="0.29"/></geometry>
    </collision>
  </link>
  <link name="LH_foot">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.1"/>
      <inertia ixx="3.6e-05" ixy="0" ixz="0" iyy="3.6e-05" iyz="0" izz="3.6e-05"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.03"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.03"/></geometry>
    </collision>
  </link>
  <joint name="LH_HAA" type="revolute">
    <origin xyz="-0.277 0.116 0" rpy="0 0 0"/>
    <parent link="base"/>
    <child link="LH_hip"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.72" upper="0.49" effort="80.0" velocity="7.5"/>
  </joint>
  <joint name="LH_HFE" type="revolute">
    <origin xyz="0 0.0635 0" rpy="0 0 0"/>
    <parent link="LH_hip"/>
    <child link="LH_thigh"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.9" upper="2.6" effort="80.0" velocity="7.5"/>
  </joint>
  <joint name="LH_KFE" type="revolute">
    <origin xyz="0 0 -0.35" rpy="0 0 0"/>
    <parent link="LH_thigh"/>
    <child link="LH_shank"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.7" upper="-0.3" effort="80.0" velocity="7.5"/>
  </joint>
  <joint name="LH_foot_fixed" type="fixed">
    <origin xyz="0 0 -0.35" rpy="0 0 0"/>
    <parent link="LH_shank"/>
    <child link="LH_foot"/>
  </joint>
  <link name="RH_hip">
    <inertial>
      <origin xyz="0 -0.03 0" rpy="0 0 0"/>
      <mass value="1.4"/>
      <inertia ixx="0.0004" ixy="0" ixz="0" iyy="0.0006" iyz="0" izz="0.0004"/>
    </inertial>
  </link>
  <link name="RH_thigh">
    <inertial>
      <origin xyz="0 0 -0.0875" rpy="0 0 0"/>
      <mass value="1.6"/>
      <inertia ixx="0.0169733" ixy="0" ixz="0" iyy="0.0169733" iyz="0" izz="0.00128"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.175" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.27"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 -0.175" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.27"/></geometry>
    </collision>
  </link>
  <link name="RH_shank">
    <inertial>
      <origin xyz="0 0 -0.175" rpy="0 0 0"/>
      <mass value="0.5"/>
      <inertia ixx="0.00521667" ixy="0" ixz="0" iyy="0.00521667" iyz="0" izz="0.000225"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.175" rpy="0 0 0"/>
      <geometry><cylinder radius="0.03" length="0.29"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 -0.175" rpy="0 0 0"/>
      <geometry><cylinder radius="0.03" length="0.29"/></geometry>
    </collision>
  </link>
  <link name="RH_foot">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.1"/>
      <inertia ixx="3.6e-05" ixy="0" ixz="0" iyy="3.6e-05" iyz="0" izz="3.6e-05"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.03"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.03"/></geometry>
    </collision>
  </link>
  <joint name="RH_HAA" type="revolute">
    <origin xyz="-0.277 -0.116 0" rpy="0 0 0"/>
    <parent link="base"/>
    <child link="RH_hip"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.72" upper="0.49" effort="80.0" velocity="7.5"/>
  </joint>
  <joint name="RH_HFE" type="revolute">
    <origin xyz="0 -0.0635 0" rpy="0 0 0"/>
    <parent link="RH_hip"/>
    <child link="RH_thigh"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.9" upper="2.6" effort="80.0" velocity="7.5"/>
  </joint>
  <joint name="RH_KFE" type="revolute">
    <origin xyz="0 0 -0.35" rpy="0 0 0"/>
    <parent link="RH_thigh"/>
    <child link="RH_shank"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.7" upper="-0.3" effort="80.0" velocity="7.5"/>
  </joint>
  <joint name="RH_foot_fixed" type="fixed">
    <origin xyz="0 0 -0.35" rpy="0 0 0"/>
    <parent link="RH_shank"/>
    <child link="RH_foot"/>
  </joint>
</robot>
