<?xml version="1.0"?>
<!-- A humanoid made up for motionc tests (tests/test_onboard.py): a fixed base link that is not
     named like a pelvis, two 6-joint legs, a 1-joint torso, 7-joint arms hanging at q = 0, and at each
     wrist a hand: a closing joint named like neither a finger nor a wrist (it carries a finger of its
     own) beside a thumb and a finger. No meshes. -->
<robot name="hand_humanoid">
  <link name="base_link"><inertial><origin xyz="0 0 0"/><mass value="5.0"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial><collision><geometry><box size="0.2 0.3 0.1"/></geometry></collision></link>
  <link name="LHipYawLink"><inertial><origin xyz="0 0 0"/><mass value="1.0"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <joint name="LHipYaw" type="revolute"><parent link="base_link"/><child link="LHipYawLink"/><origin xyz="0 0.1 -0.05" rpy="0 0 0"/><axis xyz="0 0 1"/><limit lower="-1.5" upper="1.5" velocity="6.0" effort="50.0"/></joint>
  <link name="LHipRollLink"><inertial><origin xyz="0 0 0"/><mass value="1.0"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <joint name="LHipRoll" type="revolute"><parent link="LHipYawLink"/><child link="LHipRollLink"/><origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="1 0 0"/><limit lower="-1.5" upper="1.5" velocity="6.0" effort="50.0"/></joint>
  <link name="LHipPitchLink"><inertial><origin xyz="0 0 0"/><mass value="1.0"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <joint name="LHipPitch" type="revolute"><parent link="LHipRollLink"/><child link="LHipPitchLink"/><origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 1 0"/><limit lower="-1.5" upper="1.5" velocity="6.0" effort="50.0"/></joint>
  <link name="LKneeLink"><inertial><origin xyz="0 0 0"/><mass value="1.0"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <joint name="LKnee" type="revolute"><parent link="LHipPitchLink"/><child link="LKneeLink"/><origin xyz="0 0 -0.4" rpy="0 0 0"/><axis xyz="0 1 0"/><limit lower="0.0" upper="2.5" velocity="6.0" effort="50.0"/></joint>
  <link name="LAnklePitchLink"><inertial><origin xyz="0 0 0"/><mass value="1.0"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <joint name="LAnklePitch" type="revolute"><parent link="LKneeLink"/><child link="LAnklePitchLink"/><origin xyz="0 0 -0.4" rpy="0 0 0"/><axis xyz="0 1 0"/><limit lower="-1.5" upper="1.5" velocity="6.0" effort="50.0"/></joint>
  <link name="LAnkleRollLink"><inertial><origin xyz="0 0 0"/><mass value="1.0"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <joint name="LAnkleRoll" type="revolute"><parent link="LAnklePitchLink"/><child link="LAnkleRollLink"/><origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="1 0 0"/><limit lower="-1.5" upper="1.5" velocity="6.0" effort="50.0"/></joint>
  <link name="RHipYawLink"><inertial><origin xyz="0 0 0"/><mass value="1.0"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <joint name="RHipYaw" type="revolute"><parent link="base_link"/><child link="RHipYawLink"/><origin xyz="0 -0.1 -0.05" rpy="0 0 0"/><axis xyz="0 0 1"/><limit lower="-1.5" upper="1.5" velocity="6.0" effort="50.0"/></joint>
  <link name="RHipRollLink"><inertial><origin xyz="0 0 0"/><mass value="1.0"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <joint name="RHipRoll" type="revolute"><parent link="RHipYawLink"/><child link="RHipRollLink"/><origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="1 0 0"/><limit lower="-1.5" upper="1.5" velocity="6.0" effort="50.0"/></joint>
  <link name="RHipPitchLink"><inertial><origin xyz="0 0 0"/><mass value="1.0"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <joint name="RHipPitch" type="revolute"><parent link="RHipRollLink"/><child link="RHipPitchLink"/><origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 1 0"/><limit lower="-1.5" upper="1.5" velocity="6.0" effort="50.0"/></joint>
  <link name="RKneeLink"><inertial><origin xyz="0 0 0"/><mass value="1.0"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <joint name="RKnee" type="revolute"><parent link="RHipPitchLink"/><child link="RKneeLink"/><origin xyz="0 0 -0.4" rpy="0 0 0"/><axis xyz="0 1 0"/><limit lower="0.0" upper="2.5" velocity="6.0" effort="50.0"/></joint>
  <link name="RAnklePitchLink"><inertial><origin xyz="0 0 0"/><mass value="1.0"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <joint name="RAnklePitch" type="revolute"><parent link="RKneeLink"/><child link="RAnklePitchLink"/><origin xyz="0 0 -0.4" rpy="0 0 0"/><axis xyz="0 1 0"/><limit lower="-1.5" upper="1.5" velocity="6.0" effort="50.0"/></joint>
  <link name="RAnkleRollLink"><inertial><origin xyz="0 0 0"/><mass value="1.0"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <joint name="RAnkleRoll" type="revolute"><parent link="RAnklePitchLink"/><child link="RAnkleRollLink"/><origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="1 0 0"/><limit lower="-1.5" upper="1.5" velocity="6.0" effort="50.0"/></joint>
  <link name="TorsoLink"><inertial><origin xyz="0 0 0"/><mass value="8.0"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial><collision><geometry><box size="0.2 0.3 0.4"/></geometry></collision></link>
  <joint name="TorsoYaw" type="revolute"><parent link="base_link"/><child link="TorsoLink"/><origin xyz="0 0 0.1" rpy="0 0 0"/><axis xyz="0 0 1"/><limit lower="-1.0" upper="1.0" velocity="6.0" effort="50.0"/></joint>
  <link name="LShoulderPitchLink"><inertial><origin xyz="0 0 0"/><mass value="0.8"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <joint name="LShoulderPitch" type="revolute"><parent link="TorsoLink"/><child link="LShoulderPitchLink"/><origin xyz="0 0.2 0.35" rpy="0 0 0"/><axis xyz="0 1 0"/><limit lower="-3.0" upper="1.0" velocity="6.0" effort="50.0"/></joint>
  <link name="LShoulderRollLink"><inertial><origin xyz="0 0 0"/><mass value="0.8"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <joint name="LShoulderRoll" type="revolute"><parent link="LShoulderPitchLink"/><child link="LShoulderRollLink"/><origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="1 0 0"/><limit lower="-0.3" upper="2.5" velocity="6.0" effort="50.0"/></joint>
  <link name="LShoulderYawLink"><inertial><origin xyz="0 0 0"/><mass value="0.8"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <joint name="LShoulderYaw" type="revolute"><parent link="LShoulderRollLink"/><child link="LShoulderYawLink"/><origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/><limit lower="-2.0" upper="2.0" velocity="6.0" effort="50.0"/></joint>
  <link name="LElbowLink"><inertial><origin xyz="0 0 0"/><mass value="0.8"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <joint name="LElbow" type="revolute"><parent link="LShoulderYawLink"/><child link="LElbowLink"/><origin xyz="0 0 -0.26" rpy="0 0 0"/><axis xyz="0 1 0"/><limit lower="-2.4" upper="0.05" velocity="6.0" effort="50.0"/></joint>
  <link name="LWristYawLink"><inertial><origin xyz="0 0 0"/><mass value="0.8"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <joint name="LWristYaw" type="revolute"><parent link="LElbowLink"/><child link="LWristYawLink"/><origin xyz="0 0 -0.11" rpy="0 0 0"/><axis xyz="0 0 1"/><limit lower="-2.0" upper="2.0" velocity="6.0" effort="50.0"/></joint>
  <link name="LWristRollLink"><inertial><origin xyz="0 0 0"/><mass value="0.8"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <joint name="LWristRoll" type="revolute"><parent link="LWristYawLink"/><child link="LWristRollLink"/><origin xyz="0 0 -0.11" rpy="0 0 0"/><axis xyz="1 0 0"/><limit lower="-1.2" upper="1.2" velocity="6.0" effort="50.0"/></joint>
  <link name="LWristPitchLink"><inertial><origin xyz="0 0 0"/><mass value="0.8"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <joint name="LWristPitch" type="revolute"><parent link="LWristRollLink"/><child link="LWristPitchLink"/><origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 1 0"/><limit lower="-1.2" upper="1.2" velocity="6.0" effort="50.0"/></joint>
  <link name="LHandLink"><inertial><origin xyz="0 0 0"/><mass value="0.02"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <joint name="LHand" type="revolute"><parent link="LWristPitchLink"/><child link="LHandLink"/><origin xyz="0.02 -0.01 -0.08" rpy="0 0 0"/><axis xyz="0 1 0"/><limit lower="0.0" upper="1.0" velocity="6.0" effort="50.0"/></joint>
  <link name="LThumb1Link"><inertial><origin xyz="0 0 0"/><mass value="0.02"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <joint name="LThumb1" type="revolute"><parent link="LWristPitchLink"/><child link="LThumb1Link"/><origin xyz="0.03 0.02 -0.04" rpy="0 0 0"/><axis xyz="0 1 0"/><limit lower="0.0" upper="1.0" velocity="6.0" effort="50.0"/></joint>
  <link name="LFinger21Link"><inertial><origin xyz="0 0 0"/><mass value="0.02"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <joint name="LFinger21" type="revolute"><parent link="LWristPitchLink"/><child link="LFinger21Link"/><origin xyz="0.0 0 -0.09" rpy="0 0 0"/><axis xyz="0 1 0"/><limit lower="0.0" upper="1.0" velocity="6.0" effort="50.0"/></joint>
  <link name="LFinger12Link"><inertial><origin xyz="0 0 0"/><mass value="0.01"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <joint name="LFinger12" type="revolute"><parent link="LHandLink"/><child link="LFinger12Link"/><origin xyz="0 0 -0.02" rpy="0 0 0"/><axis xyz="0 1 0"/><limit lower="0.0" upper="1.0" velocity="6.0" effort="50.0"/></joint>
  <link name="RShoulderPitchLink"><inertial><origin xyz="0 0 0"/><mass value="0.8"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <joint name="RShoulderPitch" type="revolute"><parent link="TorsoLink"/><child link="RShoulderPitchLink"/><origin xyz="0 -0.2 0.35" rpy="0 0 0"/><axis xyz="0 1 0"/><limit lower="-3.0" upper="1.0" velocity="6.0" effort="50.0"/></joint>
  <link name="RShoulderRollLink"><inertial><origin xyz="0 0 0"/><mass value="0.8"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <joint name="RShoulderRoll" type="revolute"><parent link="RShoulderPitchLink"/><child link="RShoulderRollLink"/><origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="1 0 0"/><limit lower="-2.5" upper="0.3" velocity="6.0" effort="50.0"/></joint>
  <link name="RShoulderYawLink"><inertial><origin xyz="0 0 0"/><mass value="0.8"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <joint name="RShoulderYaw" type="revolute"><parent link="RShoulderRollLink"/><child link="RShoulderYawLink"/><origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/><limit lower="-2.0" upper="2.0" velocity="6.0" effort="50.0"/></joint>
  <link name="RElbowLink"><inertial><origin xyz="0 0 0"/><mass value="0.8"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <joint name="RElbow" type="revolute"><parent link="RShoulderYawLink"/><child link="RElbowLink"/><origin xyz="0 0 -0.26" rpy="0 0 0"/><axis xyz="0 1 0"/><limit lower="-2.4" upper="0.05" velocity="6.0" effort="50.0"/></joint>
  <link name="RWristYawLink"><inertial><origin xyz="0 0 0"/><mass value="0.8"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <joint name="RWristYaw" type="revolute"><parent link="RElbowLink"/><child link="RWristYawLink"/><origin xyz="0 0 -0.11" rpy="0 0 0"/><axis xyz="0 0 1"/><limit lower="-2.0" upper="2.0" velocity="6.0" effort="50.0"/></joint>
  <link name="RWristRollLink"><inertial><origin xyz="0 0 0"/><mass value="0.8"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <joint name="RWristRoll" type="revolute"><parent link="RWristYawLink"/><child link="RWristRollLink"/><origin xyz="0 0 -0.11" rpy="0 0 0"/><axis xyz="1 0 0"/><limit lower="-1.2" upper="1.2" velocity="6.0" effort="50.0"/></joint>
  <link name="RWristPitchLink"><inertial><origin xyz="0 0 0"/><mass value="0.8"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <joint name="RWristPitch" type="revolute"><parent link="RWristRollLink"/><child link="RWristPitchLink"/><origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 1 0"/><limit lower="-1.2" upper="1.2" velocity="6.0" effort="50.0"/></joint>
  <link name="RHandLink"><inertial><origin xyz="0 0 0"/><mass value="0.02"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <joint name="RHand" type="revolute"><parent link="RWristPitchLink"/><child link="RHandLink"/><origin xyz="0.02 0.01 -0.08" rpy="0 0 0"/><axis xyz="0 1 0"/><limit lower="0.0" upper="1.0" velocity="6.0" effort="50.0"/></joint>
  <link name="RThumb1Link"><inertial><origin xyz="0 0 0"/><mass value="0.02"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <joint name="RThumb1" type="revolute"><parent link="RWristPitchLink"/><child link="RThumb1Link"/><origin xyz="0.03 -0.02 -0.04" rpy="0 0 0"/><axis xyz="0 1 0"/><limit lower="0.0" upper="1.0" velocity="6.0" effort="50.0"/></joint>
  <link name="RFinger21Link"><inertial><origin xyz="0 0 0"/><mass value="0.02"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <joint name="RFinger21" type="revolute"><parent link="RWristPitchLink"/><child link="RFinger21Link"/><origin xyz="0.0 0 -0.09" rpy="0 0 0"/><axis xyz="0 1 0"/><limit lower="0.0" upper="1.0" velocity="6.0" effort="50.0"/></joint>
  <link name="RFinger12Link"><inertial><origin xyz="0 0 0"/><mass value="0.01"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <joint name="RFinger12" type="revolute"><parent link="RHandLink"/><child link="RFinger12Link"/><origin xyz="0 0 -0.02" rpy="0 0 0"/><axis xyz="0 1 0"/><limit lower="0.0" upper="1.0" velocity="6.0" effort="50.0"/></joint>
</robot>
