<?xml version="1.0" encoding="utf-8"?>
<!--
  Franka Emika Panda (FER) with the Franka Hand, authored for Astra-MPC from the published facts
  collected in shared/franka-panda.md (section numbers below refer to that sheet).
  * Joint origins, axes and limits: §1.2, §1.3, §2.1 (the FCI joint limits). URDF has no
    acceleration or jerk fields: they live in the sidecar panda.toml next to this file.
  * Inertials: Gaz et al. 2019 identification (§3.1), link0 from franka_ros inertial.yaml,
    hand 0.73 kg at (-0.01, 0, 0.03) and fingers 0.015 kg each (§3.2).
  * Collision geometry: the franka_ros "coarse" capsules of §4.1 with radius r0 + 0.01 m (the
    safety margin recorded in panda.toml) and the four finger boxes of §4.2 without margin
    (grasping depends on their exact size; the right finger mirrors the left, y -> -y, roll -> -roll).
    Deviation from §4.1: the hand is one capsule along y fitted to the hand mesh bounding box
    (§4.6: x +-0.032, y -0.104..0.100, z -0.026..0.066; here r0 0.04 at z 0.025, axis y +-0.06),
    instead of franka_ros hand (a)/(b): hand (b) encloses the gap between the fingers and would
    collide with every grasped object. Deviation 2: link1's lower sphere centre is raised from
    the base plate (z -0.333 in link1) to the bottom of the link1 mesh (z -0.192, §4.6), so that
    link1 no longer reaches 1 cm below the mounting surface (z = 0); link0's capsule and the
    raised link1 capsule still cover the link0 and link1 meshes.
  * Capsules use the <capsule radius length/> element (axis along local z, as for cylinders),
    which urdf-rs and rapier3d-urdf read.
  * Visual geometry equals the collision geometry.
-->
<robot name="panda">
  <material name="panda_white"><color rgba="0.92 0.92 0.92 1"/></material>
  <material name="panda_dark"><color rgba="0.25 0.25 0.27 1"/></material>
  <link name="panda_link0">
    <inertial>
      <origin xyz="-0.041018 -0.00014 0.049974" rpy="0 0 0"/>
      <mass value="0.629769"/>
      <inertia ixx="0.00315" ixy="8.2904e-07" ixz="0.00015" iyy="0.00388" iyz="8.2299e-06" izz="0.004285"/>
    </inertial>
    <visual name="panda_link0_capsule0">
      <origin xyz="-0.075 0.0 0.06" rpy="0.0 1.5707963267948966 0.0"/>
      <geometry><capsule radius="0.07" length="0.03"/></geometry>
      <material name="panda_white"/>
    </visual>
    <collision name="panda_link0_capsule0">
      <origin xyz="-0.075 0.0 0.06" rpy="0.0 1.5707963267948966 0.0"/>
      <geometry><capsule radius="0.07" length="0.03"/></geometry>
    </collision>
  </link>
  <link name="panda_link1">
    <inertial>
      <origin xyz="0.003875 0.002081 -0.04762" rpy="0 0 0"/>
      <mass value="4.970684"/>
      <inertia ixx="0.70337" ixy="-0.000139" ixz="0.006772" iyy="0.70661" iyz="0.019169" izz="0.009117"/>
    </inertial>
    <visual name="panda_link1_capsule0">
      <origin xyz="0.0 0.0 -0.121" rpy="0.0 0.0 0.0"/>
      <geometry><capsule radius="0.07" length="0.142"/></geometry>
      <material name="panda_white"/>
    </visual>
    <collision name="panda_link1_capsule0">
      <origin xyz="0.0 0.0 -0.121" rpy="0.0 0.0 0.0"/>
      <geometry><capsule radius="0.07" length="0.142"/></geometry>
    </collision>
  </link>
  <link name="panda_link2">
    <inertial>
      <origin xyz="-0.003141 -0.02872 0.003495" rpy="0 0 0"/>
      <mass value="0.646926"/>
      <inertia ixx="0.007962" ixy="-0.003925" ixz="0.010254" iyy="0.02811" iyz="0.000704" izz="0.025995"/>
    </inertial>
    <visual name="panda_link2_capsule0">
      <origin xyz="0.0 0.0 0.0" rpy="0.0 0.0 0.0"/>
      <geometry><capsule radius="0.07" length="0.12"/></geometry>
      <material name="panda_white"/>
    </visual>
    <collision name="panda_link2_capsule0">
      <origin xyz="0.0 0.0 0.0" rpy="0.0 0.0 0.0"/>
      <geometry><capsule radius="0.07" length="0.12"/></geometry>
    </collision>
  </link>
  <link name="panda_link3">
    <inertial>
      <origin xyz="0.027518 0.039252 -0.066502" rpy="0 0 0"/>
      <mass value="3.228604"/>
      <inertia ixx="0.037242" ixy="-0.004761" ixz="-0.011396" iyy="0.036155" iyz="-0.012805" izz="0.01083"/>
    </inertial>
    <visual name="panda_link3_capsule0">
      <origin xyz="0.0 0.0 -0.145" rpy="0.0 0.0 0.0"/>
      <geometry><capsule radius="0.07" length="0.15"/></geometry>
      <material name="panda_white"/>
    </visual>
    <collision name="panda_link3_capsule0">
      <origin xyz="0.0 0.0 -0.145" rpy="0.0 0.0 0.0"/>
      <geometry><capsule radius="0.07" length="0.15"/></geometry>
    </collision>
  </link>
  <link name="panda_link4">
    <inertial>
      <origin xyz="-0.05317 0.104419 0.027454" rpy="0 0 0"/>
      <mass value="3.587895"/>
      <inertia ixx="0.025853" ixy="0.007796" ixz="-0.001332" iyy="0.019552" iyz="0.008641" izz="0.028323"/>
    </inertial>
    <visual name="panda_link4_capsule0">
      <origin xyz="0.0 0.0 0.0" rpy="0.0 0.0 0.0"/>
      <geometry><capsule radius="0.07" length="0.12"/></geometry>
      <material name="panda_white"/>
    </visual>
    <collision name="panda_link4_capsule0">
      <origin xyz="0.0 0.0 0.0" rpy="0.0 0.0 0.0"/>
      <geometry><capsule radius="0.07" length="0.12"/></geometry>
    </collision>
  </link>
  <link name="panda_link5">
    <inertial>
      <origin xyz="-0.011953 0.041065 -0.038437" rpy="0 0 0"/>
      <mass value="1.225946"/>
      <inertia ixx="0.035549" ixy="-0.002117" ixz="-0.004037" iyy="0.029474" iyz="0.000229" izz="0.008627"/>
    </inertial>
    <visual name="panda_link5_capsule0">
      <origin xyz="0.0 0.0 -0.26" rpy="0.0 0.0 0.0"/>
      <geometry><capsule radius="0.07" length="0.1"/></geometry>
      <material name="panda_white"/>
    </visual>
    <collision name="panda_link5_capsule0">
      <origin xyz="0.0 0.0 -0.26" rpy="0.0 0.0 0.0"/>
      <geometry><capsule radius="0.07" length="0.1"/></geometry>
    </collision>
    <visual name="panda_link5_capsule1">
      <origin xyz="0.0 0.08 -0.13" rpy="0.0 0.0 0.0"/>
      <geometry><capsule radius="0.035" length="0.14"/></geometry>
      <material name="panda_white"/>
    </visual>
    <collision name="panda_link5_capsule1">
      <origin xyz="0.0 0.08 -0.13" rpy="0.0 0.0 0.0"/>
      <geometry><capsule radius="0.035" length="0.14"/></geometry>
    </collision>
  </link>
  <link name="panda_link6">
    <inertial>
      <origin xyz="0.060149 -0.014117 -0.010517" rpy="0 0 0"/>
      <mass value="1.666555"/>
      <inertia ixx="0.001964" ixy="0.000109" ixz="-0.001158" iyy="0.004354" iyz="0.000341" izz="0.005433"/>
    </inertial>
    <visual name="panda_link6_capsule0">
      <origin xyz="0.0 0.0 -0.03" rpy="0.0 0.0 0.0"/>
      <geometry><capsule radius="0.06" length="0.08"/></geometry>
      <material name="panda_white"/>
    </visual>
    <collision name="panda_link6_capsule0">
      <origin xyz="0.0 0.0 -0.03" rpy="0.0 0.0 0.0"/>
      <geometry><capsule radius="0.06" length="0.08"/></geometry>
    </collision>
  </link>
  <link name="panda_link7">
    <inertial>
      <origin xyz="0.010517 -0.004252 0.061597" rpy="0 0 0"/>
      <mass value="0.735522"/>
      <inertia ixx="0.012516" ixy="-0.000428" ixz="-0.001196" iyy="0.010027" iyz="-0.000741" izz="0.004815"/>
    </inertial>
    <visual name="panda_link7_capsule0">
      <origin xyz="0.0 0.0 0.01" rpy="0.0 0.0 0.0"/>
      <geometry><capsule radius="0.05" length="0.14"/></geometry>
      <material name="panda_white"/>
    </visual>
    <collision name="panda_link7_capsule0">
      <origin xyz="0.0 0.0 0.01" rpy="0.0 0.0 0.0"/>
      <geometry><capsule radius="0.05" length="0.14"/></geometry>
    </collision>
    <visual name="panda_link7_capsule1">
      <origin xyz="0.04245 0.04245 0.082" rpy="0.0 1.5707963267948966 0.7853981633974483"/>
      <geometry><capsule radius="0.04" length="0.010041"/></geometry>
      <material name="panda_white"/>
    </visual>
    <collision name="panda_link7_capsule1">
      <origin xyz="0.04245 0.04245 0.082" rpy="0.0 1.5707963267948966 0.7853981633974483"/>
      <geometry><capsule radius="0.04" length="0.010041"/></geometry>
    </collision>
  </link>
  <link name="panda_link8">
  </link>
  <link name="panda_hand">
    <inertial>
      <origin xyz="-0.01 0.0 0.03" rpy="0 0 0"/>
      <mass value="0.73"/>
      <inertia ixx="0.001" ixy="0.0" ixz="0.0" iyy="0.0025" iyz="0.0" izz="0.0017"/>
    </inertial>
    <visual name="panda_hand_capsule0">
      <origin xyz="0.0 0.0 0.025" rpy="0.0 1.5707963267948966 1.5707963267948966"/>
      <geometry><capsule radius="0.05" length="0.12"/></geometry>
      <material name="panda_dark"/>
    </visual>
    <collision name="panda_hand_capsule0">
      <origin xyz="0.0 0.0 0.025" rpy="0.0 1.5707963267948966 1.5707963267948966"/>
      <geometry><capsule radius="0.05" length="0.12"/></geometry>
    </collision>
  </link>
  <link name="panda_hand_tcp">
  </link>
  <link name="panda_leftfinger">
    <inertial>
      <origin xyz="0.0 0.0 0.0" rpy="0 0 0"/>
      <mass value="0.015"/>
      <inertia ixx="2.375e-06" ixy="0.0" ixz="0.0" iyy="2.375e-06" iyz="0.0" izz="7.5e-07"/>
    </inertial>
    <visual name="panda_leftfinger_screw_mount">
      <origin xyz="0.0 0.0185 0.011" rpy="0.0 0.0 0.0"/>
      <geometry><box size="0.022 0.015 0.02"/></geometry>
      <material name="panda_dark"/>
    </visual>
    <collision name="panda_leftfinger_screw_mount">
      <origin xyz="0.0 0.0185 0.011" rpy="0.0 0.0 0.0"/>
      <geometry><box size="0.022 0.015 0.02"/></geometry>
    </collision>
    <visual name="panda_leftfinger_carriage_sledge">
      <origin xyz="0.0 0.0068 0.0022" rpy="0.0 0.0 0.0"/>
      <geometry><box size="0.022 0.0088 0.0038"/></geometry>
      <material name="panda_dark"/>
    </visual>
    <collision name="panda_leftfinger_carriage_sledge">
      <origin xyz="0.0 0.0068 0.0022" rpy="0.0 0.0 0.0"/>
      <geometry><box size="0.022 0.0088 0.0038"/></geometry>
    </collision>
    <visual name="panda_leftfinger_diagonal_finger">
      <origin xyz="0.0 0.0159 0.02835" rpy="0.5235987755982988 0.0 0.0"/>
      <geometry><box size="0.0175 0.007 0.0235"/></geometry>
      <material name="panda_dark"/>
    </visual>
    <collision name="panda_leftfinger_diagonal_finger">
      <origin xyz="0.0 0.0159 0.02835" rpy="0.5235987755982988 0.0 0.0"/>
      <geometry><box size="0.0175 0.007 0.0235"/></geometry>
    </collision>
    <visual name="panda_leftfinger_rubber_tip">
      <origin xyz="0.0 0.00758 0.04525" rpy="0.0 0.0 0.0"/>
      <geometry><box size="0.0175 0.0152 0.0185"/></geometry>
      <material name="panda_dark"/>
    </visual>
    <collision name="panda_leftfinger_rubber_tip">
      <origin xyz="0.0 0.00758 0.04525" rpy="0.0 0.0 0.0"/>
      <geometry><box size="0.0175 0.0152 0.0185"/></geometry>
    </collision>
  </link>
  <link name="panda_rightfinger">
    <inertial>
      <origin xyz="0.0 0.0 0.0" rpy="0 0 0"/>
      <mass value="0.015"/>
      <inertia ixx="2.375e-06" ixy="0.0" ixz="0.0" iyy="2.375e-06" iyz="0.0" izz="7.5e-07"/>
    </inertial>
    <visual name="panda_rightfinger_screw_mount">
      <origin xyz="0.0 -0.0185 0.011" rpy="0.0 0.0 0.0"/>
      <geometry><box size="0.022 0.015 0.02"/></geometry>
      <material name="panda_dark"/>
    </visual>
    <collision name="panda_rightfinger_screw_mount">
      <origin xyz="0.0 -0.0185 0.011" rpy="0.0 0.0 0.0"/>
      <geometry><box size="0.022 0.015 0.02"/></geometry>
    </collision>
    <visual name="panda_rightfinger_carriage_sledge">
      <origin xyz="0.0 -0.0068 0.0022" rpy="0.0 0.0 0.0"/>
      <geometry><box size="0.022 0.0088 0.0038"/></geometry>
      <material name="panda_dark"/>
    </visual>
    <collision name="panda_rightfinger_carriage_sledge">
      <origin xyz="0.0 -0.0068 0.0022" rpy="0.0 0.0 0.0"/>
      <geometry><box size="0.022 0.0088 0.0038"/></geometry>
    </collision>
    <visual name="panda_rightfinger_diagonal_finger">
      <origin xyz="0.0 -0.0159 0.02835" rpy="-0.5235987755982988 0.0 0.0"/>
      <geometry><box size="0.0175 0.007 0.0235"/></geometry>
      <material name="panda_dark"/>
    </visual>
    <collision name="panda_rightfinger_diagonal_finger">
      <origin xyz="0.0 -0.0159 0.02835" rpy="-0.5235987755982988 0.0 0.0"/>
      <geometry><box size="0.0175 0.007 0.0235"/></geometry>
    </collision>
    <visual name="panda_rightfinger_rubber_tip">
      <origin xyz="0.0 -0.00758 0.04525" rpy="0.0 0.0 0.0"/>
      <geometry><box size="0.0175 0.0152 0.0185"/></geometry>
      <material name="panda_dark"/>
    </visual>
    <collision name="panda_rightfinger_rubber_tip">
      <origin xyz="0.0 -0.00758 0.04525" rpy="0.0 0.0 0.0"/>
      <geometry><box size="0.0175 0.0152 0.0185"/></geometry>
    </collision>
  </link>
  <joint name="panda_joint1" type="revolute">
    <origin xyz="0.0 0.0 0.333" rpy="0.0 0.0 0.0"/>
    <parent link="panda_link0"/>
    <child link="panda_link1"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" effort="87.0" velocity="2.175"/>
    <dynamics damping="0.003" friction="0.0"/>
  </joint>
  <joint name="panda_joint2" type="revolute">
    <origin xyz="0.0 0.0 0.0" rpy="-1.5707963267948966 0.0 0.0"/>
    <parent link="panda_link1"/>
    <child link="panda_link2"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.7628" upper="1.7628" effort="87.0" velocity="2.175"/>
    <dynamics damping="0.003" friction="0.0"/>
  </joint>
  <joint name="panda_joint3" type="revolute">
    <origin xyz="0.0 -0.316 0.0" rpy="1.5707963267948966 0.0 0.0"/>
    <parent link="panda_link2"/>
    <child link="panda_link3"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" effort="87.0" velocity="2.175"/>
    <dynamics damping="0.003" friction="0.0"/>
  </joint>
  <joint name="panda_joint4" type="revolute">
    <origin xyz="0.0825 0.0 0.0" rpy="1.5707963267948966 0.0 0.0"/>
    <parent link="panda_link3"/>
    <child link="panda_link4"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.0718" upper="-0.0698" effort="87.0" velocity="2.175"/>
    <dynamics damping="0.003" friction="0.0"/>
  </joint>
  <joint name="panda_joint5" type="revolute">
    <origin xyz="-0.0825 0.384 0.0" rpy="-1.5707963267948966 0.0 0.0"/>
    <parent link="panda_link4"/>
    <child link="panda_link5"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" effort="12.0" velocity="2.61"/>
    <dynamics damping="0.003" friction="0.0"/>
  </joint>
  <joint name="panda_joint6" type="revolute">
    <origin xyz="0.0 0.0 0.0" rpy="1.5707963267948966 0.0 0.0"/>
    <parent link="panda_link5"/>
    <child link="panda_link6"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.0175" upper="3.7525" effort="12.0" velocity="2.61"/>
    <dynamics damping="0.003" friction="0.0"/>
  </joint>
  <joint name="panda_joint7" type="revolute">
    <origin xyz="0.088 0.0 0.0" rpy="1.5707963267948966 0.0 0.0"/>
    <parent link="panda_link6"/>
    <child link="panda_link7"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" effort="12.0" velocity="2.61"/>
    <dynamics damping="0.003" friction="0.0"/>
  </joint>
  <joint name="panda_joint8" type="fixed">
    <origin xyz="0.0 0.0 0.107" rpy="0.0 0.0 0.0"/>
    <parent link="panda_link7"/>
    <child link="panda_link8"/>
  </joint>
  <joint name="panda_hand_joint" type="fixed">
    <origin xyz="0.0 0.0 0.0" rpy="0.0 0.0 -0.7853981633974483"/>
    <parent link="panda_link8"/>
    <child link="panda_hand"/>
  </joint>
  <joint name="panda_hand_tcp_joint" type="fixed">
    <origin xyz="0.0 0.0 0.1034" rpy="0.0 0.0 0.0"/>
    <parent link="panda_hand"/>
    <child link="panda_hand_tcp"/>
  </joint>
  <joint name="panda_finger_joint1" type="prismatic">
    <origin xyz="0 0 0.0584" rpy="0 0 0"/>
    <parent link="panda_hand"/>
    <child link="panda_leftfinger"/>
    <axis xyz="0.0 1.0 0.0"/>
    <limit lower="0.0" upper="0.04" effort="100.0" velocity="0.2"/>
    <dynamics damping="0.3"/>
  </joint>
  <joint name="panda_finger_joint2" type="prismatic">
    <origin xyz="0 0 0.0584" rpy="0 0 0"/>
    <parent link="panda_hand"/>
    <child link="panda_rightfinger"/>
    <axis xyz="0.0 -1.0 0.0"/>
    <limit lower="0.0" upper="0.04" effort="100.0" velocity="0.2"/>
    <mimic joint="panda_finger_joint1" multiplier="1.0" offset="0.0"/>
    <dynamics damping="0.3"/>
  </joint>
</robot>
