<?xml version="1.0"?>
<!--
  Utah-MIT-style four-finger hand on a Unimation PUMA 560.  SI units (m, rad, kg, N·m).

  Arm: the joints (DH origins, limits, speeds, efforts) are generated from the
  constants of `arm_bridge::puma560`, the arm's one source of geometry (see the
  generated block).  Standard Denavit-Hartenberg parameters of Corke's Robotics Toolbox `Puma560`
  (a = [0, 0.4318, 0.0203, 0, 0, 0], d = [0, 0, 0.15005, 0.4318, 0, 0],
  alpha = [pi/2, 0, -pi/2, pi/2, -pi/2, 0]), shoulder 0.6718 m above `base_link`.
  Joint limits are the toolbox's qlim (Wang & Chen 1991): j1 -160..160, j2 -45..225,
  j3 -225..45, j4 -110..170, j5 -100..100, j6 -266..266 deg.  Link masses, centres of
  mass and inertias of links 2-6 are the toolbox's (Corke & Armstrong-Helouvry 1994);
  link 1 has no published mass, so it is nominal.  Velocity and effort limits are nominal
  figures for a PUMA 560, not datasheet values.

  URDF link `puma_linkI` is DH frame I-1 turned by joint I (the joint rotates about its
  own z); the joint I+1 origin carries link I's DH transform Tz(d) Tx(a) Rx(alpha).
  `puma_flange` is exactly DH frame 6 (d6 = 0: the flange frame is at the wrist centre).

  Hand: `palm` is fixed to the flange (same frame): x across the palm (90 mm), y through
  it (30 mm), z out of the wrist along the fingers (100 mm).  Index (f1), middle (f2) and
  ring (f3) stand on the palm's distal face (z = 0.1) at x = +27, 0, -27 mm; the thumb
  (f0) stands on a bracket at x = +13.5 mm, y = -45 mm, z = 0.1, turned 180 deg about z,
  so it opposes the other three.  Every finger has the same chain in its own frame
  (z along the straight finger): j0 abduction about local y, then MCP, PIP, DIP about
  local x, where + flexes the tip toward local -y.  The three fingers close toward palm
  -y, the thumb toward palm +y: they close toward each other.  Positive abduction swings
  every tip toward palm -x, the ring side (index -, ring + spreads the hand).  Knuckle
  12 mm, proximal 45 mm, middle 30 mm, distal 25 mm, 18 mm wide.

  Tactile pad: `fF_pad` on the distal palmar face (local y = -9 mm): origin at the pad
  corner, x across the finger (columns), y along the finger toward the tip (rows), z the
  outward pad normal.  16 x 16 taxels, 1 mm pitch; taxel (r, c) centre at
  (c + 0.5, r + 0.5, 0) mm.  `fF_tip`, the fingertip contact point, is the pad centre
  (8, 8, 0) mm with the pad's orientation.
-->
<robot name="dexhand_puma560">
  <material name="grey"><color rgba="0.6 0.6 0.62 1"/></material>
  <material name="dark"><color rgba="0.25 0.25 0.27 1"/></material>
  <material name="skin"><color rgba="0.85 0.75 0.65 1"/></material>
  <material name="pad"><color rgba="0.1 0.3 0.8 1"/></material>

  <link name="base_link">
    <inertial>
      <origin xyz="0 0 0.28" rpy="0 0 0"/>
      <mass value="30"/>
      <inertia ixx="0.859" ixy="0" ixz="0" iyy="0.859" iyz="0" izz="0.15"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.28" rpy="0 0 0"/>
      <geometry><cylinder radius="0.1" length="0.56"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.28" rpy="0 0 0"/>
      <geometry><cylinder radius="0.1" length="0.56"/></geometry>
    </collision>
  </link>
  <link name="puma_link1">
    <inertial>
      <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <mass value="13"/>
      <inertia ixx="0.2" ixy="0" ixz="0" iyy="0.35" iyz="0" izz="0.2"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.1" length="0.24"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.1" length="0.24"/></geometry>
    </collision>
  </link>
  <link name="puma_link2">
    <inertial>
      <origin xyz="0.068 0.006 0.2275" rpy="0 0 0"/>
      <mass value="17.4"/>
      <inertia ixx="0.13" ixy="0" ixz="0" iyy="0.524" iyz="0" izz="0.539"/>
    </inertial>
    <visual>
      <origin xyz="0.2159 0 0.05" rpy="0 0 0"/>
      <geometry><box size="0.56 0.12 0.1"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0.2159 0 0.05" rpy="0 0 0"/>
      <geometry><box size="0.56 0.12 0.1"/></geometry>
    </collision>
  </link>
  <link name="puma_link3">
    <inertial>
      <origin xyz="0 0.07 0.16415" rpy="-1.5707963267948966 0 0"/>
      <mass value="4.8"/>
      <inertia ixx="0.066" ixy="0" ixz="0" iyy="0.086" iyz="0" izz="0.0125"/>
    </inertial>
    <visual>
      <origin xyz="0.0203 0.2 0.15005" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.05" length="0.37"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0.0203 0.2 0.15005" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.05" length="0.37"/></geometry>
    </collision>
  </link>
  <link name="puma_link4">
    <inertial>
      <origin xyz="0 0 0.4508" rpy="1.5707963267948966 0 0"/>
      <mass value="0.82"/>
      <inertia ixx="0.0018" ixy="0" ixz="0" iyy="0.0013" iyz="0" izz="0.0018"/>
    </inertial>
  </link>
  <link name="puma_link5">
    <inertial>
      <origin xyz="0 0 0" rpy="-1.5707963267948966 0 0"/>
      <mass value="0.34"/>
      <inertia ixx="0.0003" ixy="0" ixz="0" iyy="0.0004" iyz="0" izz="0.0003"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.045"/></geometry>
      <material name="dark"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.045"/></geometry>
    </collision>
  </link>
  <link name="puma_link6">
    <inertial>
      <origin xyz="0 0 0.032" rpy="0 0 0"/>
      <mass value="0.09"/>
      <inertia ixx="0.00015" ixy="0" ixz="0" iyy="0.00015" iyz="0" izz="4e-05"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.01" rpy="0 0 0"/>
      <geometry><cylinder radius="0.032" length="0.02"/></geometry>
      <material name="dark"/>
    </visual>
    <collision>
      <origin xyz="0 0 -0.01" rpy="0 0 0"/>
      <geometry><cylinder radius="0.032" length="0.02"/></geometry>
    </collision>
  </link>
  <!-- BEGIN arm joints: generated from arm_bridge::puma560 by its arm_urdf example; do not edit -->
  <joint name="puma_j1" type="revolute">
    <parent link="base_link"/>
    <child link="puma_link1"/>
    <origin xyz="0 0 0.6718" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.792526803190927" upper="2.792526803190927" effort="97.6" velocity="2"/>
  </joint>
  <joint name="puma_j2" type="revolute">
    <parent link="puma_link1"/>
    <child link="puma_link2"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.7853981633974483" upper="3.9269908169872414" effort="186.4" velocity="2"/>
  </joint>
  <joint name="puma_j3" type="revolute">
    <parent link="puma_link2"/>
    <child link="puma_link3"/>
    <origin xyz="0.4318 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.9269908169872414" upper="0.7853981633974483" effort="89.4" velocity="2"/>
  </joint>
  <joint name="puma_j4" type="revolute">
    <parent link="puma_link3"/>
    <child link="puma_link4"/>
    <origin xyz="0.0203 0 0.15005" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.9198621771937625" upper="2.9670597283903604" effort="24.2" velocity="4"/>
  </joint>
  <joint name="puma_j5" type="revolute">
    <parent link="puma_link4"/>
    <child link="puma_link5"/>
    <origin xyz="0 0 0.4318" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.7453292519943295" upper="1.7453292519943295" effort="20.1" velocity="4"/>
  </joint>
  <joint name="puma_j6" type="revolute">
    <parent link="puma_link5"/>
    <child link="puma_link6"/>
    <origin xyz="0 0 0" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-4.642575810304916" upper="4.642575810304916" effort="21.3" velocity="4"/>
  </joint>
  <link name="puma_flange"/>
  <joint name="puma_flange_joint" type="fixed">
    <parent link="puma_link6"/>
    <child link="puma_flange"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <!-- END arm joints -->

  <link name="palm">
    <inertial>
      <origin xyz="0 -0.004 0.05" rpy="0 0 0"/>
      <mass value="0.45"/>
      <inertia ixx="0.00040875" ixy="0" ixz="0" iyy="0.00067875" iyz="0" izz="0.0003375"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.05" rpy="0 0 0"/>
      <geometry><box size="0.09 0.03 0.1"/></geometry>
      <material name="skin"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.05" rpy="0 0 0"/>
      <geometry><box size="0.09 0.03 0.1"/></geometry>
    </collision>
    <visual>
      <origin xyz="0.0135 -0.0345 0.09" rpy="0 0 0"/>
      <geometry><box size="0.024 0.039 0.02"/></geometry>
      <material name="skin"/>
    </visual>
    <collision>
      <origin xyz="0.0135 -0.0345 0.09" rpy="0 0 0"/>
      <geometry><box size="0.024 0.039 0.02"/></geometry>
    </collision>
  </link>
  <joint name="palm_joint" type="fixed">
    <parent link="puma_flange"/>
    <child link="palm"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>

  <!-- finger 0: thumb -->
  <link name="f0_base">
    <inertial>
      <origin xyz="0 0 0.006" rpy="0 0 0"/>
      <mass value="0.012"/>
      <inertia ixx="4.68e-07" ixy="0" ixz="0" iyy="4.68e-07" iyz="0" izz="6.48e-07"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.006" rpy="0 0 0"/>
      <geometry><box size="0.018 0.018 0.012"/></geometry>
      <material name="dark"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.006" rpy="0 0 0"/>
      <geometry><box size="0.018 0.018 0.012"/></geometry>
    </collision>
  </link>
  <link name="f0_proximal">
    <inertial>
      <origin xyz="0 0 0.0225" rpy="0 0 0"/>
      <mass value="0.03"/>
      <inertia ixx="5.67e-06" ixy="0" ixz="0" iyy="5.67e-06" iyz="0" izz="1.215e-06"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.0225" rpy="0 0 0"/>
      <geometry><cylinder radius="0.009" length="0.045"/></geometry>
      <material name="skin"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.0225" rpy="0 0 0"/>
      <geometry><cylinder radius="0.009" length="0.045"/></geometry>
    </collision>
  </link>
  <link name="f0_middle">
    <inertial>
      <origin xyz="0 0 0.015" rpy="0 0 0"/>
      <mass value="0.02"/>
      <inertia ixx="1.86125e-06" ixy="0" ixz="0" iyy="1.86125e-06" iyz="0" izz="7.225e-07"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.015" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0085" length="0.03"/></geometry>
      <material name="skin"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.015" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0085" length="0.03"/></geometry>
    </collision>
  </link>
  <link name="f0_distal">
    <inertial>
      <origin xyz="0 0 0.0125" rpy="0 0 0"/>
      <mass value="0.015"/>
      <inertia ixx="1.18625e-06" ixy="0" ixz="0" iyy="1.18625e-06" iyz="0" izz="8.1e-07"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.0125" rpy="0 0 0"/>
      <geometry><box size="0.018 0.018 0.025"/></geometry>
      <material name="skin"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.0125" rpy="0 0 0"/>
      <geometry><box size="0.018 0.018 0.025"/></geometry>
    </collision>
  </link>
  <link name="f0_tip"/>
  <link name="f0_pad">
    <visual>
      <origin xyz="0.008 0.008 -0.0005" rpy="0 0 0"/>
      <geometry><box size="0.016 0.016 0.001"/></geometry>
      <material name="pad"/>
    </visual>
  </link>
  <joint name="f0_j0" type="revolute">
    <parent link="palm"/>
    <child link="f0_base"/>
    <origin xyz="0.0135 -0.045 0.1" rpy="0 0 3.141592653589793"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.3490658503988659" upper="0.3490658503988659" effort="0.5" velocity="8"/>
  </joint>
  <joint name="f0_j1" type="revolute">
    <parent link="f0_base"/>
    <child link="f0_proximal"/>
    <origin xyz="0 0 0.012" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.17453292519943295" upper="1.5707963267948966" effort="0.5" velocity="8"/>
  </joint>
  <joint name="f0_j2" type="revolute">
    <parent link="f0_proximal"/>
    <child link="f0_middle"/>
    <origin xyz="0 0 0.045" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="0" upper="1.7453292519943295" effort="0.4" velocity="8"/>
  </joint>
  <joint name="f0_j3" type="revolute">
    <parent link="f0_middle"/>
    <child link="f0_distal"/>
    <origin xyz="0 0 0.03" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="0" upper="1.3962634015954636" effort="0.3" velocity="8"/>
  </joint>
  <joint name="f0_pad_joint" type="fixed">
    <parent link="f0_distal"/>
    <child link="f0_pad"/>
    <origin xyz="-0.008 -0.009 0.007" rpy="1.5707963267948966 0 0"/>
  </joint>
  <joint name="f0_tip_joint" type="fixed">
    <parent link="f0_distal"/>
    <child link="f0_tip"/>
    <origin xyz="0 -0.009 0.015" rpy="1.5707963267948966 0 0"/>
  </joint>

  <!-- finger 1: index -->
  <link name="f1_base">
    <inertial>
      <origin xyz="0 0 0.006" rpy="0 0 0"/>
      <mass value="0.012"/>
      <inertia ixx="4.68e-07" ixy="0" ixz="0" iyy="4.68e-07" iyz="0" izz="6.48e-07"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.006" rpy="0 0 0"/>
      <geometry><box size="0.018 0.018 0.012"/></geometry>
      <material name="dark"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.006" rpy="0 0 0"/>
      <geometry><box size="0.018 0.018 0.012"/></geometry>
    </collision>
  </link>
  <link name="f1_proximal">
    <inertial>
      <origin xyz="0 0 0.0225" rpy="0 0 0"/>
      <mass value="0.03"/>
      <inertia ixx="5.67e-06" ixy="0" ixz="0" iyy="5.67e-06" iyz="0" izz="1.215e-06"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.0225" rpy="0 0 0"/>
      <geometry><cylinder radius="0.009" length="0.045"/></geometry>
      <material name="skin"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.0225" rpy="0 0 0"/>
      <geometry><cylinder radius="0.009" length="0.045"/></geometry>
    </collision>
  </link>
  <link name="f1_middle">
    <inertial>
      <origin xyz="0 0 0.015" rpy="0 0 0"/>
      <mass value="0.02"/>
      <inertia ixx="1.86125e-06" ixy="0" ixz="0" iyy="1.86125e-06" iyz="0" izz="7.225e-07"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.015" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0085" length="0.03"/></geometry>
      <material name="skin"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.015" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0085" length="0.03"/></geometry>
    </collision>
  </link>
  <link name="f1_distal">
    <inertial>
      <origin xyz="0 0 0.0125" rpy="0 0 0"/>
      <mass value="0.015"/>
      <inertia ixx="1.18625e-06" ixy="0" ixz="0" iyy="1.18625e-06" iyz="0" izz="8.1e-07"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.0125" rpy="0 0 0"/>
      <geometry><box size="0.018 0.018 0.025"/></geometry>
      <material name="skin"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.0125" rpy="0 0 0"/>
      <geometry><box size="0.018 0.018 0.025"/></geometry>
    </collision>
  </link>
  <link name="f1_tip"/>
  <link name="f1_pad">
    <visual>
      <origin xyz="0.008 0.008 -0.0005" rpy="0 0 0"/>
      <geometry><box size="0.016 0.016 0.001"/></geometry>
      <material name="pad"/>
    </visual>
  </link>
  <joint name="f1_j0" type="revolute">
    <parent link="palm"/>
    <child link="f1_base"/>
    <origin xyz="0.027 0 0.1" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-0.3490658503988659" upper="0.3490658503988659" effort="0.5" velocity="8"/>
  </joint>
  <joint name="f1_j1" type="revolute">
    <parent link="f1_base"/>
    <child link="f1_proximal"/>
    <origin xyz="0 0 0.012" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.17453292519943295" upper="1.5707963267948966" effort="0.5" velocity="8"/>
  </joint>
  <joint name="f1_j2" type="revolute">
    <parent link="f1_proximal"/>
    <child link="f1_middle"/>
    <origin xyz="0 0 0.045" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="0" upper="1.7453292519943295" effort="0.4" velocity="8"/>
  </joint>
  <joint name="f1_j3" type="revolute">
    <parent link="f1_middle"/>
    <child link="f1_distal"/>
    <origin xyz="0 0 0.03" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="0" upper="1.3962634015954636" effort="0.3" velocity="8"/>
  </joint>
  <joint name="f1_pad_joint" type="fixed">
    <parent link="f1_distal"/>
    <child link="f1_pad"/>
    <origin xyz="-0.008 -0.009 0.007" rpy="1.5707963267948966 0 0"/>
  </joint>
  <joint name="f1_tip_joint" type="fixed">
    <parent link="f1_distal"/>
    <child link="f1_tip"/>
    <origin xyz="0 -0.009 0.015" rpy="1.5707963267948966 0 0"/>
  </joint>

  <!-- finger 2: middle -->
  <link name="f2_base">
    <inertial>
      <origin xyz="0 0 0.006" rpy="0 0 0"/>
      <mass value="0.012"/>
      <inertia ixx="4.68e-07" ixy="0" ixz="0" iyy="4.68e-07" iyz="0" izz="6.48e-07"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.006" rpy="0 0 0"/>
      <geometry><box size="0.018 0.018 0.012"/></geometry>
      <material name="dark"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.006" rpy="0 0 0"/>
      <geometry><box size="0.018 0.018 0.012"/></geometry>
    </collision>
  </link>
  <link name="f2_proximal">
    <inertial>
      <origin xyz="0 0 0.0225" rpy="0 0 0"/>
      <mass value="0.03"/>
      <inertia ixx="5.67e-06" ixy="0" ixz="0" iyy="5.67e-06" iyz="0" izz="1.215e-06"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.0225" rpy="0 0 0"/>
      <geometry><cylinder radius="0.009" length="0.045"/></geometry>
      <material name="skin"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.0225" rpy="0 0 0"/>
      <geometry><cylinder radius="0.009" length="0.045"/></geometry>
    </collision>
  </link>
  <link name="f2_middle">
    <inertial>
      <origin xyz="0 0 0.015" rpy="0 0 0"/>
      <mass value="0.02"/>
      <inertia ixx="1.86125e-06" ixy="0" ixz="0" iyy="1.86125e-06" iyz="0" izz="7.225e-07"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.015" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0085" length="0.03"/></geometry>
      <material name="skin"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.015" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0085" length="0.03"/></geometry>
    </collision>
  </link>
  <link name="f2_distal">
    <inertial>
      <origin xyz="0 0 0.0125" rpy="0 0 0"/>
      <mass value="0.015"/>
      <inertia ixx="1.18625e-06" ixy="0" ixz="0" iyy="1.18625e-06" iyz="0" izz="8.1e-07"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.0125" rpy="0 0 0"/>
      <geometry><box size="0.018 0.018 0.025"/></geometry>
      <material name="skin"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.0125" rpy="0 0 0"/>
      <geometry><box size="0.018 0.018 0.025"/></geometry>
    </collision>
  </link>
  <link name="f2_tip"/>
  <link name="f2_pad">
    <visual>
      <origin xyz="0.008 0.008 -0.0005" rpy="0 0 0"/>
      <geometry><box size="0.016 0.016 0.001"/></geometry>
      <material name="pad"/>
    </visual>
  </link>
  <joint name="f2_j0" type="revolute">
    <parent link="palm"/>
    <child link="f2_base"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-0.3490658503988659" upper="0.3490658503988659" effort="0.5" velocity="8"/>
  </joint>
  <joint name="f2_j1" type="revolute">
    <parent link="f2_base"/>
    <child link="f2_proximal"/>
    <origin xyz="0 0 0.012" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.17453292519943295" upper="1.5707963267948966" effort="0.5" velocity="8"/>
  </joint>
  <joint name="f2_j2" type="revolute">
    <parent link="f2_proximal"/>
    <child link="f2_middle"/>
    <origin xyz="0 0 0.045" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="0" upper="1.7453292519943295" effort="0.4" velocity="8"/>
  </joint>
  <joint name="f2_j3" type="revolute">
    <parent link="f2_middle"/>
    <child link="f2_distal"/>
    <origin xyz="0 0 0.03" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="0" upper="1.3962634015954636" effort="0.3" velocity="8"/>
  </joint>
  <joint name="f2_pad_joint" type="fixed">
    <parent link="f2_distal"/>
    <child link="f2_pad"/>
    <origin xyz="-0.008 -0.009 0.007" rpy="1.5707963267948966 0 0"/>
  </joint>
  <joint name="f2_tip_joint" type="fixed">
    <parent link="f2_distal"/>
    <child link="f2_tip"/>
    <origin xyz="0 -0.009 0.015" rpy="1.5707963267948966 0 0"/>
  </joint>

  <!-- finger 3: ring -->
  <link name="f3_base">
    <inertial>
      <origin xyz="0 0 0.006" rpy="0 0 0"/>
      <mass value="0.012"/>
      <inertia ixx="4.68e-07" ixy="0" ixz="0" iyy="4.68e-07" iyz="0" izz="6.48e-07"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.006" rpy="0 0 0"/>
      <geometry><box size="0.018 0.018 0.012"/></geometry>
      <material name="dark"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.006" rpy="0 0 0"/>
      <geometry><box size="0.018 0.018 0.012"/></geometry>
    </collision>
  </link>
  <link name="f3_proximal">
    <inertial>
      <origin xyz="0 0 0.0225" rpy="0 0 0"/>
      <mass value="0.03"/>
      <inertia ixx="5.67e-06" ixy="0" ixz="0" iyy="5.67e-06" iyz="0" izz="1.215e-06"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.0225" rpy="0 0 0"/>
      <geometry><cylinder radius="0.009" length="0.045"/></geometry>
      <material name="skin"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.0225" rpy="0 0 0"/>
      <geometry><cylinder radius="0.009" length="0.045"/></geometry>
    </collision>
  </link>
  <link name="f3_middle">
    <inertial>
      <origin xyz="0 0 0.015" rpy="0 0 0"/>
      <mass value="0.02"/>
      <inertia ixx="1.86125e-06" ixy="0" ixz="0" iyy="1.86125e-06" iyz="0" izz="7.225e-07"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.015" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0085" length="0.03"/></geometry>
      <material name="skin"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.015" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0085" length="0.03"/></geometry>
    </collision>
  </link>
  <link name="f3_distal">
    <inertial>
      <origin xyz="0 0 0.0125" rpy="0 0 0"/>
      <mass value="0.015"/>
      <inertia ixx="1.18625e-06" ixy="0" ixz="0" iyy="1.18625e-06" iyz="0" izz="8.1e-07"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.0125" rpy="0 0 0"/>
      <geometry><box size="0.018 0.018 0.025"/></geometry>
      <material name="skin"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.0125" rpy="0 0 0"/>
      <geometry><box size="0.018 0.018 0.025"/></geometry>
    </collision>
  </link>
  <link name="f3_tip"/>
  <link name="f3_pad">
    <visual>
      <origin xyz="0.008 0.008 -0.0005" rpy="0 0 0"/>
      <geometry><box size="0.016 0.016 0.001"/></geometry>
      <material name="pad"/>
    </visual>
  </link>
  <joint name="f3_j0" type="revolute">
    <parent link="palm"/>
    <child link="f3_base"/>
    <origin xyz="-0.027 0 0.1" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-0.3490658503988659" upper="0.3490658503988659" effort="0.5" velocity="8"/>
  </joint>
  <joint name="f3_j1" type="revolute">
    <parent link="f3_base"/>
    <child link="f3_proximal"/>
    <origin xyz="0 0 0.012" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.17453292519943295" upper="1.5707963267948966" effort="0.5" velocity="8"/>
  </joint>
  <joint name="f3_j2" type="revolute">
    <parent link="f3_proximal"/>
    <child link="f3_middle"/>
    <origin xyz="0 0 0.045" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="0" upper="1.7453292519943295" effort="0.4" velocity="8"/>
  </joint>
  <joint name="f3_j3" type="revolute">
    <parent link="f3_middle"/>
    <child link="f3_distal"/>
    <origin xyz="0 0 0.03" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="0" upper="1.3962634015954636" effort="0.3" velocity="8"/>
  </joint>
  <joint name="f3_pad_joint" type="fixed">
    <parent link="f3_distal"/>
    <child link="f3_pad"/>
    <origin xyz="-0.008 -0.009 0.007" rpy="1.5707963267948966 0 0"/>
  </joint>
  <joint name="f3_tip_joint" type="fixed">
    <parent link="f3_distal"/>
    <child link="f3_tip"/>
    <origin xyz="0 -0.009 0.015" rpy="1.5707963267948966 0 0"/>
  </joint>
</robot>
