<?xml version="1.0"?>
<!-- Bundled PR2 model of torch-causal-pc, written by tools/author_pr2_primitives.py (do not edit by hand).
     Joint origins, axes and limits: those of the real PR2 description (pr2_description, pr2.urdf).
     Frozen joints (fixed here): laser_tilt_mount_joint at 0 rad; every finger joint at 0.548 rad (open).
     Collision geometry: per link the smallest enclosing box/cylinder of the real collision mesh, inflated by
     0.0001 m, or for the loosely fitted links (base, torso, shoulder pans) of the parts of the mesh cut
     across a link axis; base_link also carries one vertical cylinder per caster enclosing the caster at any
     rotation.
     No visual geometry, no inertia, no meshes: for kinematics and collision checking only. -->
<robot name="pr2_bundled">

  <link name="base_footprint"/>
  <link name="base_link">
    <collision>
      <origin xyz="-0.282254698 0 0.475726931" rpy="0 -0 0"/>
      <geometry><box size="0.103932821 0.470674978 0.361096292"/></geometry>
    </collision>
    <collision>
      <origin xyz="0 0 0.147639392" rpy="0 -0 0"/>
      <geometry><box size="0.668442216 0.668442216 0.295478785"/></geometry>
    </collision>
    <collision>
      <origin xyz="0.2246 0.2246 0.074633901" rpy="0 0 0"/>
      <geometry><cylinder radius="0.100100001" length="0.2428322"/></geometry>
    </collision>
    <collision>
      <origin xyz="0.2246 -0.2246 0.074633901" rpy="0 0 0"/>
      <geometry><cylinder radius="0.100100001" length="0.2428322"/></geometry>
    </collision>
    <collision>
      <origin xyz="-0.2246 0.2246 0.074633901" rpy="0 0 0"/>
      <geometry><cylinder radius="0.100100001" length="0.2428322"/></geometry>
    </collision>
    <collision>
      <origin xyz="-0.2246 -0.2246 0.074633901" rpy="0 0 0"/>
      <geometry><cylinder radius="0.100100001" length="0.2428322"/></geometry>
    </collision>
  </link>
  <link name="base_bellow_link">
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="0.05 0.37 0.3"/></geometry>
    </collision>
  </link>
  <link name="torso_lift_link">
    <collision>
      <origin xyz="-0.0880482011 0 0.231005171" rpy="0 -0 0"/>
      <geometry><box size="0.399409119 0.527455893 0.166256794"/></geometry>
    </collision>
    <collision>
      <origin xyz="-0.152075375 0 0.0464976221" rpy="0 -0 0"/>
      <geometry><box size="0.271336133 0.41622996 0.203158304"/></geometry>
    </collision>
    <collision>
      <origin xyz="-0.0556200653 0 -0.280490756" rpy="0 -0 0"/>
      <geometry><box size="0.0784255128 0.156651022 0.451218453"/></geometry>
    </collision>
    <collision>
      <origin xyz="-0.153401956 0 -0.280490756" rpy="0 -0 0"/>
      <geometry><box size="0.117538269 0.33003768 0.451218453"/></geometry>
    </collision>
  </link>
  <link name="laser_tilt_mount_link">
    <collision>
      <origin xyz="-0.00275784705 0 0.00547862186" rpy="0 -1.57079633 -1.57079633"/>
      <geometry><cylinder radius="0.0642708142" length="0.162832659"/></geometry>
    </collision>
  </link>
  <link name="head_pan_link">
    <collision>
      <origin xyz="0.0158573836 0.000756919384 0.00675571337" rpy="0 -0 0"/>
      <geometry><box size="0.257891085 0.321491715 0.145434399"/></geometry>
    </collision>
  </link>
  <link name="head_tilt_link">
    <collision>
      <origin xyz="-0.0507730708 -0.00035745712 0.100620873" rpy="0 1.57079633 1.56511234"/>
      <geometry><box size="0.109234494 0.263774939 0.294173571"/></geometry>
    </collision>
  </link>
  <link name="r_shoulder_pan_link">
    <collision>
      <origin xyz="0.147204251 0.101514146 -0.0059075755" rpy="0 -0 0"/>
      <geometry><box size="0.15733763 0.050760691 0.26723366"/></geometry>
    </collision>
    <collision>
      <origin xyz="0.148665288 -0.101874011 -0.00638601572" rpy="0 -0 0"/>
      <geometry><box size="0.160259703 0.0501902924 0.267292426"/></geometry>
    </collision>
    <collision>
      <origin xyz="-0.0291788269 0.000162012875 -0.174657844" rpy="0 -0 0"/>
      <geometry><box size="0.195828526 0.253949266 0.633426946"/></geometry>
    </collision>
  </link>
  <link name="r_shoulder_lift_link">
    <collision>
      <origin xyz="-0.00269686431 -0.000306896865 0.000370688736" rpy="0 -0 0"/>
      <geometry><box size="0.248693716 0.152978015 0.254209441"/></geometry>
    </collision>
  </link>
  <link name="r_upper_arm_roll_link">
    <collision>
      <origin xyz="0.129620001 1.79301018e-14 0" rpy="1.57079633 -0 1.57079633"/>
      <geometry><cylinder radius="0.0735448544" length="0.0216999914"/></geometry>
    </collision>
  </link>
  <link name="r_upper_arm_link">
    <collision>
      <origin xyz="0.215510053 -0.000818247082 -0.00471562128" rpy="1.58973044 0.0107092008 -1.57290504"/>
      <geometry><box size="0.152772986 0.166517845 0.536188711"/></geometry>
    </collision>
  </link>
  <link name="r_elbow_flex_link">
    <collision>
      <origin xyz="0.00610502437 -0.000552073121 8.45715404e-05" rpy="0 -0 0"/>
      <geometry><box size="0.173002396 0.0930278267 0.16034953"/></geometry>
    </collision>
  </link>
  <link name="r_forearm_roll_link">
    <collision>
      <origin xyz="0.0410000449 -2.06327323e-05 -2.62615337e-05" rpy="1.57079633 -0 1.57079633"/>
      <geometry><cylinder radius="0.0419410656" length="0.131200089"/></geometry>
    </collision>
  </link>
  <link name="r_forearm_link">
    <collision>
      <origin xyz="0.225195763 1.14042621e-05 0.00896398381" rpy="0.0824757356 1.54104602 0.0789207133"/>
      <geometry><box size="0.119205867 0.11929709 0.263705616"/></geometry>
    </collision>
  </link>
  <link name="r_wrist_flex_link">
    <collision>
      <origin xyz="-0.0047314476 0.000167655845 -0.00154832762" rpy="-0.0099302932 0.00991629659 -1.56574818"/>
      <geometry><box size="0.042768988 0.0649558209 0.0778598781"/></geometry>
    </collision>
  </link>
  <link name="r_wrist_roll_link">
    <collision>
      <origin xyz="0.0332499258 6.18050169e-05 -1.30351594e-05" rpy="1.57079633 -0 1.57079633"/>
      <geometry><cylinder radius="0.0192031844" length="0.0171003382"/></geometry>
    </collision>
  </link>
  <link name="r_gripper_palm_link">
    <collision>
      <origin xyz="0.0776312882 0.000194293839 4.88106161e-06" rpy="0 -0 0"/>
      <geometry><cylinder radius="0.0526652847" length="0.0486792423"/></geometry>
    </collision>
  </link>
  <link name="r_gripper_l_finger_link">
    <collision>
      <origin xyz="0.0422771749 0.0205099476 -3.47938633e-05" rpy="1.5722019 0.00162979539 -1.51351655"/>
      <geometry><box size="0.0535593718 0.0552720612 0.104079566"/></geometry>
    </collision>
  </link>
  <link name="r_gripper_r_finger_link">
    <collision>
      <origin xyz="0.0422771749 -0.0205099476 3.47938633e-05" rpy="1.56939076 0.00162979539 -1.6280761"/>
      <geometry><box size="0.0535593718 0.0552720612 0.104079566"/></geometry>
    </collision>
  </link>
  <link name="r_gripper_l_finger_tip_link">
    <collision>
      <origin xyz="-0.000189084411 -3.53722749e-05 0.000455971195" rpy="2.21431335 1.53930669 1.54783623"/>
      <geometry><box size="0.0226041147 0.0287940799 0.0669948176"/></geometry>
    </collision>
  </link>
  <link name="r_gripper_r_finger_tip_link">
    <collision>
      <origin xyz="-0.000189084411 3.53722749e-05 -0.000455971195" rpy="0.927279301 1.53930669 1.59375642"/>
      <geometry><box size="0.0226041147 0.0287940799 0.0669948176"/></geometry>
    </collision>
  </link>
  <link name="r_gripper_tool_frame"/>
  <link name="l_shoulder_pan_link">
    <collision>
      <origin xyz="0.147204251 0.101514146 -0.0059075755" rpy="0 -0 0"/>
      <geometry><box size="0.15733763 0.050760691 0.26723366"/></geometry>
    </collision>
    <collision>
      <origin xyz="0.148665288 -0.101874011 -0.00638601572" rpy="0 -0 0"/>
      <geometry><box size="0.160259703 0.0501902924 0.267292426"/></geometry>
    </collision>
    <collision>
      <origin xyz="-0.0291788269 0.000162012875 -0.174657844" rpy="0 -0 0"/>
      <geometry><box size="0.195828526 0.253949266 0.633426946"/></geometry>
    </collision>
  </link>
  <link name="l_shoulder_lift_link">
    <collision>
      <origin xyz="-0.00269686431 -0.000306896865 0.000370688736" rpy="0 -0 0"/>
      <geometry><box size="0.248693716 0.152978015 0.254209441"/></geometry>
    </collision>
  </link>
  <link name="l_upper_arm_roll_link">
    <collision>
      <origin xyz="0.129620001 1.79301018e-14 0" rpy="1.57079633 -0 1.57079633"/>
      <geometry><cylinder radius="0.0735448544" length="0.0216999914"/></geometry>
    </collision>
  </link>
  <link name="l_upper_arm_link">
    <collision>
      <origin xyz="0.215510053 -0.000818247082 -0.00471562128" rpy="1.58973044 0.0107092008 -1.57290504"/>
      <geometry><box size="0.152772986 0.166517845 0.536188711"/></geometry>
    </collision>
  </link>
  <link name="l_elbow_flex_link">
    <collision>
      <origin xyz="0.00610502437 -0.000552073121 8.45715404e-05" rpy="0 -0 0"/>
      <geometry><box size="0.173002396 0.0930278267 0.16034953"/></geometry>
    </collision>
  </link>
  <link name="l_forearm_roll_link">
    <collision>
      <origin xyz="0.0410000449 -2.06327323e-05 -2.62615337e-05" rpy="1.57079633 -0 1.57079633"/>
      <geometry><cylinder radius="0.0419410656" length="0.131200089"/></geometry>
    </collision>
  </link>
  <link name="l_forearm_link">
    <collision>
      <origin xyz="0.225195763 1.14042621e-05 0.00896398381" rpy="0.0824757356 1.54104602 0.0789207133"/>
      <geometry><box size="0.119205867 0.11929709 0.263705616"/></geometry>
    </collision>
  </link>
  <link name="l_wrist_flex_link">
    <collision>
      <origin xyz="-0.0047314476 0.000167655845 -0.00154832762" rpy="-0.0099302932 0.00991629659 -1.56574818"/>
      <geometry><box size="0.042768988 0.0649558209 0.0778598781"/></geometry>
    </collision>
  </link>
  <link name="l_wrist_roll_link">
    <collision>
      <origin xyz="0.0332499258 6.18050169e-05 -1.30351594e-05" rpy="1.57079633 -0 1.57079633"/>
      <geometry><cylinder radius="0.0192031844" length="0.0171003382"/></geometry>
    </collision>
  </link>
  <link name="l_gripper_palm_link">
    <collision>
      <origin xyz="0.0776312882 0.000194293839 4.88106161e-06" rpy="0 -0 0"/>
      <geometry><cylinder radius="0.0526652847" length="0.0486792423"/></geometry>
    </collision>
  </link>
  <link name="l_gripper_l_finger_link">
    <collision>
      <origin xyz="0.0422771749 0.0205099476 -3.47938633e-05" rpy="1.5722019 0.00162979539 -1.51351655"/>
      <geometry><box size="0.0535593718 0.0552720612 0.104079566"/></geometry>
    </collision>
  </link>
  <link name="l_gripper_r_finger_link">
    <collision>
      <origin xyz="0.0422771749 -0.0205099476 3.47938633e-05" rpy="1.56939076 0.00162979539 -1.6280761"/>
      <geometry><box size="0.0535593718 0.0552720612 0.104079566"/></geometry>
    </collision>
  </link>
  <link name="l_gripper_l_finger_tip_link">
    <collision>
      <origin xyz="-0.000189084411 -3.53722749e-05 0.000455971195" rpy="2.21431335 1.53930669 1.54783623"/>
      <geometry><box size="0.0226041147 0.0287940799 0.0669948176"/></geometry>
    </collision>
  </link>
  <link name="l_gripper_r_finger_tip_link">
    <collision>
      <origin xyz="-0.000189084411 3.53722749e-05 -0.000455971195" rpy="0.927279301 1.53930669 1.59375642"/>
      <geometry><box size="0.0226041147 0.0287940799 0.0669948176"/></geometry>
    </collision>
  </link>
  <link name="l_gripper_tool_frame"/>
  <joint name="base_footprint_joint" type="fixed">
    <parent link="base_footprint"/>
    <child link="base_link"/>
    <origin xyz="0 0 0.051" rpy="0 0 0"/>
  </joint>
  <joint name="base_bellow_joint" type="fixed">
    <parent link="base_link"/>
    <child link="base_bellow_link"/>
    <origin xyz="-0.29 0 0.8" rpy="0 0 0"/>
  </joint>
  <joint name="torso_lift_joint" type="prismatic">
    <parent link="base_link"/>
    <child link="torso_lift_link"/>
    <origin xyz="-0.05 0 0.739675" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="0.0" upper="0.33" effort="10000" velocity="0.013"/>
  </joint>
  <joint name="laser_tilt_mount_joint" type="fixed">
    <parent link="torso_lift_link"/>
    <child link="laser_tilt_mount_link"/>
    <origin xyz="0.09893 0 0.227" rpy="0 -0 0"/>
  </joint>
  <joint name="head_pan_joint" type="revolute">
    <parent link="torso_lift_link"/>
    <child link="head_pan_link"/>
    <origin xyz="-0.01707 0 0.38145" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.007" upper="3.007" effort="2.645" velocity="6"/>
  </joint>
  <joint name="head_tilt_joint" type="revolute">
    <parent link="head_pan_link"/>
    <child link="head_tilt_link"/>
    <origin xyz="0.068 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.471238" upper="1.39626" effort="18" velocity="5"/>
  </joint>
  <joint name="r_shoulder_pan_joint" type="revolute">
    <parent link="torso_lift_link"/>
    <child link="r_shoulder_pan_link"/>
    <origin xyz="0 -0.188 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.2853981634" upper="0.714601836603" effort="30" velocity="2.088"/>
  </joint>
  <joint name="r_shoulder_lift_joint" type="revolute">
    <parent link="r_shoulder_pan_link"/>
    <child link="r_shoulder_lift_link"/>
    <origin xyz="0.1 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.5236" upper="1.3963" effort="30" velocity="2.082"/>
  </joint>
  <joint name="r_upper_arm_roll_joint" type="revolute">
    <parent link="r_shoulder_lift_link"/>
    <child link="r_upper_arm_roll_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-3.9" upper="0.8" effort="30" velocity="3.27"/>
  </joint>
  <joint name="r_upper_arm_joint" type="fixed">
    <parent link="r_upper_arm_roll_link"/>
    <child link="r_upper_arm_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <joint name="r_elbow_flex_joint" type="revolute">
    <parent link="r_upper_arm_link"/>
    <child link="r_elbow_flex_link"/>
    <origin xyz="0.4 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.3213" upper="0.00" effort="30" velocity="3.3"/>
  </joint>
  <joint name="r_forearm_roll_joint" type="continuous">
    <parent link="r_elbow_flex_link"/>
    <child link="r_forearm_roll_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit effort="30" velocity="3.6"/>
  </joint>
  <joint name="r_forearm_joint" type="fixed">
    <parent link="r_forearm_roll_link"/>
    <child link="r_forearm_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <joint name="r_wrist_flex_joint" type="revolute">
    <parent link="r_forearm_link"/>
    <child link="r_wrist_flex_link"/>
    <origin xyz="0.321 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.18" upper="0.0" effort="10" velocity="3.078"/>
  </joint>
  <joint name="r_wrist_roll_joint" type="continuous">
    <parent link="r_wrist_flex_link"/>
    <child link="r_wrist_roll_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit effort="10" velocity="3.6"/>
  </joint>
  <joint name="r_gripper_palm_joint" type="fixed">
    <parent link="r_wrist_roll_link"/>
    <child link="r_gripper_palm_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <joint name="r_gripper_l_finger_joint" type="fixed">
    <parent link="r_gripper_palm_link"/>
    <child link="r_gripper_l_finger_link"/>
    <origin xyz="0.07691 0.01 0" rpy="0 -0 0.548"/>
  </joint>
  <joint name="r_gripper_r_finger_joint" type="fixed">
    <parent link="r_gripper_palm_link"/>
    <child link="r_gripper_r_finger_link"/>
    <origin xyz="0.07691 -0.01 0" rpy="0 -0 -0.548"/>
  </joint>
  <joint name="r_gripper_l_finger_tip_joint" type="fixed">
    <parent link="r_gripper_l_finger_link"/>
    <child link="r_gripper_l_finger_tip_link"/>
    <origin xyz="0.09137 0.00495 0" rpy="0 -0 -0.548"/>
  </joint>
  <joint name="r_gripper_r_finger_tip_joint" type="fixed">
    <parent link="r_gripper_r_finger_link"/>
    <child link="r_gripper_r_finger_tip_link"/>
    <origin xyz="0.09137 -0.00495 0" rpy="0 -0 0.548"/>
  </joint>
  <joint name="r_gripper_tool_joint" type="fixed">
    <parent link="r_gripper_palm_link"/>
    <child link="r_gripper_tool_frame"/>
    <origin xyz="0.18 0 0" rpy="0 0 0"/>
  </joint>
  <joint name="l_shoulder_pan_joint" type="revolute">
    <parent link="torso_lift_link"/>
    <child link="l_shoulder_pan_link"/>
    <origin xyz="0 0.188 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.714601836603" upper="2.2853981634" effort="30" velocity="2.088"/>
  </joint>
  <joint name="l_shoulder_lift_joint" type="revolute">
    <parent link="l_shoulder_pan_link"/>
    <child link="l_shoulder_lift_link"/>
    <origin xyz="0.1 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.5236" upper="1.3963" effort="30" velocity="2.082"/>
  </joint>
  <joint name="l_upper_arm_roll_joint" type="revolute">
    <parent link="l_shoulder_lift_link"/>
    <child link="l_upper_arm_roll_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.8" upper="3.9" effort="30" velocity="3.27"/>
  </joint>
  <joint name="l_upper_arm_joint" type="fixed">
    <parent link="l_upper_arm_roll_link"/>
    <child link="l_upper_arm_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <joint name="l_elbow_flex_joint" type="revolute">
    <parent link="l_upper_arm_link"/>
    <child link="l_elbow_flex_link"/>
    <origin xyz="0.4 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.3213" upper="0.00" effort="30" velocity="3.3"/>
  </joint>
  <joint name="l_forearm_roll_joint" type="continuous">
    <parent link="l_elbow_flex_link"/>
    <child link="l_forearm_roll_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit effort="30" velocity="3.6"/>
  </joint>
  <joint name="l_forearm_joint" type="fixed">
    <parent link="l_forearm_roll_link"/>
    <child link="l_forearm_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <joint name="l_wrist_flex_joint" type="revolute">
    <parent link="l_forearm_link"/>
    <child link="l_wrist_flex_link"/>
    <origin xyz="0.321 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.18" upper="0.0" effort="10" velocity="3.078"/>
  </joint>
  <joint name="l_wrist_roll_joint" type="continuous">
    <parent link="l_wrist_flex_link"/>
    <child link="l_wrist_roll_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit effort="10" velocity="3.6"/>
  </joint>
  <joint name="l_gripper_palm_joint" type="fixed">
    <parent link="l_wrist_roll_link"/>
    <child link="l_gripper_palm_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <joint name="l_gripper_l_finger_joint" type="fixed">
    <parent link="l_gripper_palm_link"/>
    <child link="l_gripper_l_finger_link"/>
    <origin xyz="0.07691 0.01 0" rpy="0 -0 0.548"/>
  </joint>
  <joint name="l_gripper_r_finger_joint" type="fixed">
    <parent link="l_gripper_palm_link"/>
    <child link="l_gripper_r_finger_link"/>
    <origin xyz="0.07691 -0.01 0" rpy="0 -0 -0.548"/>
  </joint>
  <joint name="l_gripper_l_finger_tip_joint" type="fixed">
    <parent link="l_gripper_l_finger_link"/>
    <child link="l_gripper_l_finger_tip_link"/>
    <origin xyz="0.09137 0.00495 0" rpy="0 -0 -0.548"/>
  </joint>
  <joint name="l_gripper_r_finger_tip_joint" type="fixed">
    <parent link="l_gripper_r_finger_link"/>
    <child link="l_gripper_r_finger_tip_link"/>
    <origin xyz="0.09137 -0.00495 0" rpy="0 -0 0.548"/>
  </joint>
  <joint name="l_gripper_tool_joint" type="fixed">
    <parent link="l_gripper_palm_link"/>
    <child link="l_gripper_tool_frame"/>
    <origin xyz="0.18 0 0" rpy="0 0 0"/>
  </joint>
</robot>
