<?xml version="1.0"?>
<robot name="lite3">
  <link name="TORSO">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="6"/>
      <inertia ixx="0.020128" ixy="0" ixz="0" iyy="0.06445" iyz="0" izz="0.078178"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="0.35 0.184 0.08"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="0.35 0.184 0.08"/></geometry>
    </collision>
  </link>
  <link name="FL_HIP">
    <inertial>
      <origin xyz="0 0.03 0" rpy="0 0 0"/>
      <mass value="0.55"/>
      <inertia ixx="0.0004" ixy="0" ixz="0" iyy="0.0006" iyz="0" izz="0.0004"/>
    </inertial>
  </link>
  <link name="FL_THIGH">
    <inertial>
      <origin xyz="0 0 -0.05" rpy="0 0 0"/>
      <mass value="0.86"/>
      <inertia ixx="0.00297073" ixy="0" ixz="0" iyy="0.00297073" iyz="0" izz="0.00020812"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.1" rpy="0 0 0"/>
      <geometry><cylinder radius="0.022" length="0.156"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 -0.1" rpy="0 0 0"/>
      <geometry><cylinder radius="0.022" length="0.156"/></geometry>
    </collision>
  </link>
  <link name="FL_SHANK">
    <inertial>
      <origin xyz="0 0 -0.105" rpy="0 0 0"/>
      <mass value="0.15"/>
      <inertia ixx="0.00056085" ixy="0" ixz="0" iyy="0.00056085" iyz="0" izz="1.92e-05"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.105" rpy="0 0 0"/>
      <geometry><cylinder radius="0.016" length="0.172"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 -0.105" rpy="0 0 0"/>
      <geometry><cylinder radius="0.016" length="0.172"/></geometry>
    </collision>
  </link>
  <link name="FL_FOOT">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.03"/>
      <inertia ixx="5.808e-06" ixy="0" ixz="0" iyy="5.808e-06" iyz="0" izz="5.808e-06"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.022"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.022"/></geometry>
    </collision>
  </link>
  <joint name="FL_HipX_joint" type="revolute">
    <origin xyz="0.1745 0.062 0" rpy="0 0 0"/>
    <parent link="TORSO"/>
    <child link="FL_HIP"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.523" upper="0.523" effort="24.0" velocity="26.2"/>
  </joint>
  <joint name="FL_HipY_joint" type="revolute">
    <origin xyz="0 0.0985 0" rpy="0 0 0"/>
    <parent link="FL_HIP"/>
    <child link="FL_THIGH"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.314" upper="2.67" effort="24.0" velocity="26.2"/>
  </joint>
  <joint name="FL_Knee_joint" type="revolute">
    <origin xyz="0 0 -0.2" rpy="0 0 0"/>
    <parent link="FL_THIGH"/>
    <child link="FL_SHANK"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.792" upper="-0.524" effort="36.0" velocity="17.3"/>
  </joint>
  <joint name="FL_Foot_fixed" type="fixed">
    <origin xyz="0 0 -0.21" rpy="0 0 0"/>
    <parent link="FL_SHANK"/>
    <child link="FL_FOOT"/>
  </joint>
  <link name="FR_HIP">
    <inertial>
      <origin xyz="0 -0.03 0" rpy="0 0 0"/>
      <mass value="0.55"/>
      <inertia ixx="0.0004" ixy="0" ixz="0" iyy="0.0006" iyz="0" izz="0.0004"/>
    </inertial>
  </link>
  <link name="FR_THIGH">
    <inertial>
      <origin xyz="0 0 -0.05" rpy="0 0 0"/>
      <mass value="0.86"/>
      <inertia ixx="0.00297073" ixy="0" ixz="0" iyy="0.00297073" iyz="0" izz="0.00020812"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.1" rpy="0 0 0"/>
      <geometry><cylinder radius="0.022" length="0.156"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 -0.1" rpy="0 0 0"/>
      <geometry><cylinder radius="0.022" length="0.156"/></geometry>
    </collision>
  </link>
  <link name="FR_SHANK">
    <inertial>
      <origin xyz="0 0 -0.105" rpy="0 0 0"/>
      <mass value="0.15"/>
      <inertia ixx="0.00056085" ixy="0" ixz="0" iyy="0.00056085" iyz="0" izz="1.92e-05"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.105" rpy="0 0 0"/>
      <geometry><cylinder radius="0.016" length="0.172"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 -0.105" rpy="0 0 0"/>
      <geometry><cylinder radius="0.016" length="0.172"/></geometry>
    </collision>
  </link>
  <link name="FR_FOOT">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.03"/>
      <inertia ixx="5.808e-06" ixy="0" ixz="0" iyy="5.808e-06" iyz="0" izz="5.808e-06"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.022"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.022"/></geometry>
    </collision>
  </link>
  <joint name="FR_HipX_joint" type="revolute">
    <origin xyz="0.1745 -0.062 0" rpy="0 0 0"/>
    <parent link="TORSO"/>
    <child link="FR_HIP"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.523" upper="0.523" effort="24.0" velocity="26.2"/>
  </joint>
  <joint name="FR_HipY_joint" type="revolute">
    <origin xyz="0 -0.0985 0" rpy="0 0 0"/>
    <parent link="FR_HIP"/>
    <child link="FR_THIGH"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.314" upper="2.67" effort="24.0" velocity="26.2"/>
  </joint>
  <joint name="FR_Knee_joint" type="revolute">
    <origin xyz="0 0 -0.2" rpy="0 0 0"/>
    <parent link="FR_THIGH"/>
    <child link="FR_SHANK"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.792" upper="-0.524" effort="36.0" velocity="17.3"/>
  </joint>
  <joint name="FR_Foot_fixed" type="fixed">
    <origin xyz="0 0 -0.21" rpy="0 0 0"/>
    <parent link="FR_SHANK"/>
    <child link="FR_FOOT"/>
  </joint>
  <link name="HL_HIP">
    <inertial>
      <origin xyz="0 0.03 0" rpy="0 0 0"/>
      <mass value="0.55"/>
      <inertia ixx="0.0004" ixy="0" ixz="0" iyy="0.0006" iyz="0" izz="0.0004"/>
    </inertial>
  </link>
  <link name="HL_THIGH">
    <inertial>
      <origin xyz="0 0 -0.05" rpy="0 0 0"/>
      <mass value="0.86"/>
      <inertia ixx="0.00297073" ixy="0" ixz="0" iyy="0.00297073" iyz="0" izz="0.00020812"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.1" rpy="0 0 0"/>
      <geometry><cylinder radius="0.022" length="0.156"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 -0.1" rpy="0 0 0"/>
      <geometry><cylinder radius="0.022" length="0.156"/></geometry>
    </collision>
  </link>
  <link name="HL_SHANK">
    <inertial>
      <origin xyz="0 0 -0.105" rpy="0 0 0"/>
      <mass value="0.15"/>
      <inertia ixx="0.00056085" ixy="0" ixz="0" iyy="0.00056085" iyz="0" izz="1.92e-05"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.105" rpy="0 0 0"/>
      <geometry><cylinder radius="0.016" length="0.172"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 -0.105" rpy="0 0 0"/>
      <geometry><cylinder radius="0.016" length="0.172"/></geometry>
    </collision>
  </link>
  <link name="HL_FOOT">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.03"/>
      <inertia ixx="5.808e-06" ixy="0" ixz="0" iyy="5.808e-06" iyz="0" izz="5.808e-06"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.022"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.022"/></geometry>
    </collision>
  </link>
  <joint name="HL_HipX_joint" type="revolute">
    <origin xyz="-0.1745 0.062 0" rpy="0 0 0"/>
    <parent link="TORSO"/>
    <child link="HL_HIP"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.523" upper="0.523" effort="24.0" velocity="26.2"/>
  </joint>
  <joint name="HL_HipY_joint" type="revolute">
    <origin xyz="0 0.0985 0" rpy="0 0 0"/>
    <parent link="HL_HIP"/>
    <child link="HL_THIGH"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.314" upper="2.67" effort="24.0" velocity="26.2"/>
  </joint>
  <joint name="HL_Knee_joint" type="revolute">
    <origin xyz="0 0 -0.2" rpy="0 0 0"/>
    <parent link="HL_THIGH"/>
    <child link="HL_SHANK"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.792" upper="-0.524" effort="36.0" velocity="17.3"/>
  </joint>
  <joint name="HL_Foot_fixed" type="fixed">
    <origin xyz="0 0 -0.21" rpy="0 0 0"/>
    <parent link="HL_SHANK"/>
    <child link="HL_FOOT"/>
  </joint>
  <link name="HR_HIP">
    <inertial>
      <origin xyz="0 -0.03 0" rpy="0 0 0"/>
      <mass value="0.55"/>
      <inertia ixx="0.0004" ixy="0" ixz="0" iyy="0.0006" iyz="0" izz="0.0004"/>
    </inertial>
  </link>
  <link name="HR_THIGH">
    <inertial>
      <origin xyz="0 0 -0.05" rpy="0 0 0"/>
      <mass value="0.86"/>
      <inertia ixx="0.00297073" ixy="0" ixz="0" iyy="0.00297073" iyz="0" izz="0.00020812"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.1" rpy="0 0 0"/>
      <geometry><cylinder radius="0.022" length="0.156"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 -0.1" rpy="0 0 0"/>
      <geometry><cylinder radius="0.022" length="0.156"/></geometry>
    </collision>
  </link>
  <link name="HR_SHANK">
    <inertial>
      <origin xyz="0 0 -0.105" rpy="0 0 0"/>
      <mass value="0.15"/>
      <inertia ixx="0.00056085" ixy="0" ixz="0" iyy="0.00056085" iyz="0" izz="1.92e-05"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.105" rpy="0 0 0"/>
      <geometry><cylinder radius="0.016" length="0.172"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 -0.105" rpy="0 0 0"/>
      <geometry><cylinder radius="0.016" length="0.172"/></geometry>
    </collision>
  </link>
  <link name="HR_FOOT">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.03"/>
      <inertia ixx="5.808e-06" ixy="0" ixz="0" iyy="5.808e-06" iyz="0" izz="5.808e-06"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.022"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.022"/></geometry>
    </collision>
  </link>
  <joint name="HR_HipX_joint" type="revolute">
    <origin xyz="-0.1745 -0.062 0" rpy="0 0 0"/>
    <parent link="TORSO"/>
    <child link="HR_HIP"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.523" upper="0.523" effort="24.0" velocity="26.2"/>
  </joint>
  <joint name="HR_HipY_joint" type="revolute">
    <origin xyz="0 -0.0985 0" rpy="0 0 0"/>
    <parent link="HR_HIP"/>
    <child link="HR_THIGH"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.314" upper="2.67" effort="24.0" velocity="26.2"/>
  </joint>
  <joint name="HR_Knee_joint" type="revolute">
    <origin xyz="0 0 -0.2" rpy="0 0 0"/>
    <parent link="HR_THIGH"/>
    <child link="HR_SHANK"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.792" upper="-0.524" effort="36.0" velocity="17.3"/>
  </joint>
  <joint name="HR_Foot_fixed" type="fixed">
    <origin xyz="0 0 -0.21" rpy="0 0 0"/>
    <parent link="HR_SHANK"/>
    <child link="HR_FOOT"/>
  </joint>
</robot>
