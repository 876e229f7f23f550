<?xml version="1.0" ?>
<!-- Staubli TX60L (6-DOF). Expanded from ros-industrial/staubli_experimental staubli_tx60_support/urdf/tx60l.xacro @ 256a71acea2161b64e12af1a6b925a7f26695007 (materials from ros-industrial/staubli staubli_resources @ 367d92ec7432867d9ba87c3399d49a940c4afc67). License: Apache-2.0 (see LICENSE). CHANGES: xacro expanded; ROS package-URI mesh paths rewritten to relative meshes/...; nothing else changed. Test copy in reachgrasp tests/data: <visual> elements removed (the visual meshes are not shipped here). -->
<robot name="staubli_tx60l">
  <!-- colours based on RAL values supplied by Staubli -->
  <!-- all RAL colours converted using http://www.visual-graphics.de/en/customer-care/ral-colours -->
  <!-- default colours for robots -->
  <!-- links: main serial chain -->
  <link name="base_link">
    <collision>
      <origin rpy="0 0 0" xyz="0 0 0"/>
      <geometry>
        <mesh filename="meshes/tx60/collision/base_link.stl"/>
      </geometry>
    </collision>
    <inertial>
      <mass value="4.65971957"/>
      <origin rpy="0.0 0.0 0.0" xyz="-0.00257355 -0.00039402 0.08786146"/>
      <inertia ixx="0.02319781" ixy="0.00023234" ixz="0.00162421" iyy="0.02621322" iyz="0.00008092" izz="0.02286303"/>
    </inertial>
  </link>
  <link name="link_1">
    <collision>
      <origin rpy="0 0 0" xyz="0 0 0"/>
      <geometry>
        <mesh filename="meshes/tx60/collision/link_1.stl"/>
      </geometry>
    </collision>
    <inertial>
      <mass value="6.99103376"/>
      <origin rpy="0.0 0.0 0.0" xyz="0.00000000 0.02467680 -0.05265925"/>
      <inertia ixx="0.05672953" ixy="0.00000037" ixz="-0.00000049" iyy="0.04909238" iyz="0.01016069" izz="0.03457565"/>
    </inertial>
  </link>
  <link name="link_2">
    <collision>
      <origin rpy="0 0 0" xyz="0 0 0"/>
      <geometry>
        <mesh filename="meshes/tx60l/collision/link_2.stl"/>
      </geometry>
    </collision>
    <inertial>
      <mass value="5.21353000"/>
      <origin rpy="0.0 0.0 0.0" xyz="-0.00000322 0.17137541 0.17514843"/>
      <inertia ixx="0.13669961" ixy="0.00000038" ixz="-0.00000068" iyy="0.14393633" iyz="-0.00049262" izz="0.01130291"/>
    </inertial>
  </link>
  <link name="link_3">
    <collision>
      <origin rpy="0 0 0" xyz="0 0 0"/>
      <geometry>
        <mesh filename="meshes/tx60/collision/link_3.stl"/>
      </geometry>
    </collision>
    <inertial>
      <mass value="4.52768000"/>
      <origin rpy="0.0 0.0 0.0" xyz="0.00424668 0.02553862 -0.00735408"/>
      <inertia ixx="0.02469218" ixy="0.00032528" ixz="0.00063194" iyy="0.02222651" iyz="-0.00155762" izz="0.01657366"/>
    </inertial>
  </link>
  <link name="link_4">
    <collision>
      <origin rpy="0 0 0" xyz="0 0 0"/>
      <geometry>
        <mesh filename="meshes/tx60l/collision/link_4.stl"/>
      </geometry>
    </collision>
    <inertial>
      <mass value="3.48055000"/>
      <origin rpy="0.0 0.0 0.0" xyz="-0.00134244 -0.00000186 0.28816464"/>
      <inertia ixx="0.03950054" ixy="0.00000004" ixz="-0.00063419" iyy="0.03813828" iyz="-0.00000002" izz="0.00610289"/>
    </inertial>
  </link>
  <link name="link_5">
    <collision>
      <origin rpy="0 0 0" xyz="0 0 0"/>
      <geometry>
        <mesh filename="meshes/tx60/collision/link_5.stl"/>
      </geometry>
    </collision>
    <inertial>
      <mass value="0.16254714"/>
      <origin rpy="0.0 0.0 0.0" xyz="-0.00000105 0.00000000 0.01268974"/>
      <inertia ixx="0.00012557" ixy="0.00000000" ixz="0.00000000" iyy="0.00013289" iyz="0.00000000" izz="0.00006342"/>
    </inertial>
  </link>
  <link name="link_6">
    <collision>
      <origin rpy="0 0 0" xyz="0 0 0"/>
      <geometry>
        <mesh filename="meshes/tx60/collision/link_6.stl"/>
      </geometry>
    </collision>
    <inertial>
      <mass value="0.00820000"/>
      <origin rpy="0.0 0.0 0.0" xyz="-0.00022629 0.00000000 -0.00597808"/>
      <inertia ixx="0.00000096" ixy="0.00000000" ixz="0.00000000" iyy="0.00000093" iyz="0.00000000" izz="0.00000154"/>
    </inertial>
  </link>
  <!-- joints: main serial chain -->
  <joint name="joint_1" type="revolute">
    <origin rpy="0 0 0" xyz="0 0 0.375"/>
    <parent link="base_link"/>
    <child link="link_1"/>
    <axis xyz="0 0 1"/>
    <!-- from Staubli instruction manual:
      (1) effort limit = 126 Nm if floor mounted
      (2) effort limit = 40 Nm if wall mounted -->
    <limit effort="126.0" lower="-3.141592653589793" upper="3.141592653589793" velocity="7.592182246175334"/>
    <dynamics damping="0.0" friction="0.0"/>
  </joint>
  <joint name="joint_2" type="revolute">
    <origin rpy="0 0 0" xyz="0 0 0"/>
    <parent link="link_1"/>
    <child link="link_2"/>
    <axis xyz="0 1 0"/>
    <limit effort="47.0" lower="-2.2252947962927703" upper="2.2252947962927703" velocity="6.719517620178169"/>
    <dynamics damping="0.0" friction="0.0"/>
  </joint>
  <joint name="joint_3" type="revolute">
    <origin rpy="0 0 0" xyz="0 0.02 0.40"/>
    <parent link="link_2"/>
    <child link="link_3"/>
    <axis xyz="0 1 0"/>
    <limit effort="32.0" lower="-2.6616271092913526" upper="2.6616271092913526" velocity="8.726646259971648"/>
    <dynamics damping="0.0" friction="0.0"/>
  </joint>
  <joint name="joint_4" type="revolute">
    <origin rpy="0 0 0" xyz="0 0 0"/>
    <parent link="link_3"/>
    <child link="link_4"/>
    <axis xyz="0 0 1"/>
    <limit effort="7.0" lower="-4.71238898038469" upper="4.71238898038469" velocity="17.36602605734358"/>
    <dynamics damping="0.0" friction="0.0"/>
  </joint>
  <joint name="joint_5" type="revolute">
    <origin rpy="0 0 0" xyz="0 0 0.45"/>
    <parent link="link_4"/>
    <child link="link_5"/>
    <axis xyz="0 1 0"/>
    <limit effort="8.0" lower="-2.138028333693054" upper="2.3125612588924866" velocity="18.58775653373961"/>
    <dynamics damping="0.0" friction="0.0"/>
  </joint>
  <joint name="joint_6" type="revolute">
    <origin rpy="0 0 0" xyz="0 0 0.07"/>
    <parent link="link_5"/>
    <child link="link_6"/>
    <axis xyz="0 0 1"/>
    <limit effort="2.0" lower="-4.71238898038469" upper="4.71238898038469" velocity="25.220007691318063"/>
    <dynamics damping="0.0" friction="0.0"/>
  </joint>
  <!-- ROS-Industrial 'base' frame: base_link to Staubli World Coordinates transform -->
  <link name="base"/>
  <joint name="base_link-base" type="fixed">
    <origin rpy="0 0 0" xyz="0 0 0.375"/>
    <parent link="base_link"/>
    <child link="base"/>
  </joint>
  <!-- ROS-Industrial 'flange' frame: attachment point for EEF models -->
  <link name="flange"/>
  <joint name="joint_6-flange" type="fixed">
    <origin rpy="0 -1.5707963267948966 0" xyz="0 0 0"/>
    <parent link="link_6"/>
    <child link="flange"/>
  </joint>
  <!-- ROS-Industrial 'tool0' frame: all-zeros tool frame -->
  <link name="tool0"/>
  <joint name="flange-tool0" type="fixed">
    <origin rpy="0 1.5707963267948966 0" xyz="0 0 0"/>
    <parent link="flange"/>
    <child link="tool0"/>
  </joint>
</robot>
