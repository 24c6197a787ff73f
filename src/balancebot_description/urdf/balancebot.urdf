<?xml version="1.0"?>
<!-- balancebot: the two-wheeled self-balancing robot of the paper (Table 2), as the planar model
     of balancebot_sim (dynamics.py, sensors.py) sees it.

     Frames (REP-103, x forward, y left, z up):
     * base_link: the axle centre, tilting with the body (pitch about +y = the tilt theta,
       positive when the top leans forward). odom -> base_link = (x, 0, r) and pitch theta.
     * chassis_link: M_c (chassis/train mass) as a point mass on the axle: it translates with the
       axle and its tilt does not matter (the cart of the IPOC model).
     * body_link: M_p (pendulum/body mass) lumped at l = com_distance_m above the axle; its own
       inertia about its CoM is J_B = body_inertia_com_kgm2 = 0 (Table 2 gives J_p = M_p l^2
       about the axle, i.e. a point mass: J_p = 0.52 * 0.25^2 = 0.0325 kg m^2).
     * imu_link: the MPU6050, imu_height_m = 0.10 m above the axle along body z, axes = body axes
       (balancebot_sim SensorParams.imu_height_m, specific_force_body).
     * left_wheel_link / right_wheel_link: continuous joints left_wheel_joint / right_wheel_joint
       (the names of joint_states), axis +y, at y = +-D/2 (D = wheel_base_m = 0.14 m). The joint
       angle is the encoder angle, RELATIVE TO THE BODY (phi_rel = x / r - theta). Wheel mass
       M_w = 0.10 kg, radius r = 0.04 m, J_w = M_w r^2 / 2 = 8.0e-5 kg m^2 about the axle; the
       two diameters (ixx, izz = M_w r^2 / 4 = 4.0e-5) are the thin disc's (not in Table 2).
     Visual geometry is illustrative (a box and two discs), not measured. -->
<robot name="balancebot">
  <material name="body_grey"><color rgba="0.55 0.57 0.60 1.0"/></material>
  <material name="wheel_black"><color rgba="0.10 0.10 0.10 1.0"/></material>
  <material name="imu_blue"><color rgba="0.15 0.35 0.85 1.0"/></material>

  <link name="base_link"/>

  <link name="chassis_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="1.80"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="0.06 0.12 0.04"/></geometry>
      <material name="body_grey"/>
    </visual>
  </link>
  <joint name="chassis_joint" type="fixed">
    <parent link="base_link"/>
    <child link="chassis_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>

  <link name="body_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.52"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="0.05 0.10 0.44"/></geometry>
      <material name="body_grey"/>
    </visual>
  </link>
  <joint name="body_joint" type="fixed">
    <parent link="base_link"/>
    <child link="body_link"/>
    <origin xyz="0 0 0.25" rpy="0 0 0"/>
  </joint>

  <link name="imu_link">
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="0.02 0.016 0.004"/></geometry>
      <material name="imu_blue"/>
    </visual>
  </link>
  <joint name="imu_joint" type="fixed">
    <parent link="base_link"/>
    <child link="imu_link"/>
    <origin xyz="0 0 0.10" rpy="0 0 0"/>
  </joint>

  <link name="left_wheel_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.10"/>
      <inertia ixx="4.0e-5" ixy="0" ixz="0" iyy="8.0e-5" iyz="0" izz="4.0e-5"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.04" length="0.02"/></geometry>
      <material name="wheel_black"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.04" length="0.02"/></geometry>
    </collision>
  </link>
  <joint name="left_wheel_joint" type="continuous">
    <parent link="base_link"/>
    <child link="left_wheel_link"/>
    <origin xyz="0 0.07 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
  </joint>

  <link name="right_wheel_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.10"/>
      <inertia ixx="4.0e-5" ixy="0" ixz="0" iyy="8.0e-5" iyz="0" izz="4.0e-5"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.04" length="0.02"/></geometry>
      <material name="wheel_black"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.04" length="0.02"/></geometry>
    </collision>
  </link>
  <joint name="right_wheel_joint" type="continuous">
    <parent link="base_link"/>
    <child link="right_wheel_link"/>
    <origin xyz="0 -0.07 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
  </joint>
</robot>
