<!-- Ruina: motionc's own approximation of the dual-arm humanoid of Li et al. (2024).
     About 1.60 m tall, about 50 kg, base fixed to the world (it stands on a mobile platform).
     Kinematic chain: pelvis (fixed, the root frame) - 1-DOF hip pitch - 3-DOF waist (yaw, roll,
     pitch) - torso - two 7-DOF arms (shoulder pitch/roll/yaw intersecting, elbow pitch, wrist
     yaw/pitch/roll intersecting). Every body frame is aligned with the pelvis at q = 0, where the
     arms hang straight down with the palms facing the thighs. Upper arm 0.28 m, forearm 0.25 m.
     This file is the single source of truth for Pinocchio (buildModelFromMJCF) and MuJoCo.
     Frames: x forward, y left, z up. Units: metres, kilograms, radians. -->
<mujoco model="ruina">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast"/>

  <default>
    <joint damping="2.0" armature="0.05" frictionloss="0.1"/>
    <geom type="capsule" contype="1" conaffinity="3" condim="3" rgba="0.75 0.77 0.80 1"/>
    <position kp="400" kv="20" inheritrange="1"/>
    <default class="arm">
      <geom rgba="0.30 0.45 0.70 1"/>
    </default>
    <default class="hand">
      <geom rgba="0.85 0.65 0.45 1"/>
    </default>
  </default>

  <visual>
    <global offwidth="1280" offheight="720"/>
  </visual>

  <asset>
    <texture type="2d" name="grid" builtin="checker" rgb1="0.20 0.25 0.30" rgb2="0.15 0.18 0.22" width="256" height="256"/>
    <material name="grid" texture="grid" texrepeat="8 8" texuniform="true"/>
  </asset>

  <worldbody>
    <light pos="1.5 -1.0 3.0" dir="-0.5 0.3 -1" directional="true"/>
    <geom name="floor" type="plane" size="3 3 0.05" material="grid" contype="2" conaffinity="2"/>
    <!-- mobile platform: fixed to the world -->
    <body name="base" pos="0 0 0">
      <inertial pos="0 0 0.25" mass="20" diaginertia="0.9 0.9 1.2"/>
      <geom name="platform" type="box" pos="0 0 0.31" size="0.25 0.22 0.29" rgba="0.25 0.25 0.28 1" contype="2" conaffinity="2"/>
      <body name="pelvis" pos="0 0 0.80">
        <inertial pos="0 0 0" mass="4.0" diaginertia="0.030 0.015 0.030"/>
        <geom name="pelvis_geom" fromto="0 -0.06 0 0 0.06 0" size="0.075"/>
        <body name="hip_link" pos="0 0 0.05">
          <inertial pos="0 0 0.03" mass="1.5" diaginertia="0.004 0.004 0.004"/>
          <joint name="hip_pitch" axis="0 1 0" range="-0.30 0.90"/>
          <body name="waist_yaw_link" pos="0 0 0.06">
            <inertial pos="0 0 0" mass="1.0" diaginertia="0.002 0.002 0.002"/>
            <joint name="waist_yaw" axis="0 0 1" range="-1.20 1.20"/>
            <body name="waist_roll_link" pos="0 0 0">
              <inertial pos="0 0 0" mass="0.8" diaginertia="0.0015 0.0015 0.0015"/>
              <joint name="waist_roll" axis="1 0 0" range="-0.40 0.40"/>
              <body name="torso" pos="0 0 0">
                <inertial pos="0 0 0.22" mass="14.0" diaginertia="0.30 0.22 0.12"/>
                <joint name="waist_pitch" axis="0 1 0" range="-0.35 0.60"/>
                <!-- chest and waist: 6 cm capsules across, 12 / 11.5 cm to each side, narrower than the
                     shoulders (their drives sit outboard): arms hanging straight clear the chest by
                     3.8 cm, where the operator's arms pass (docs/collision.md) -->
                <geom name="torso_geom" fromto="0 -0.03 0.20 0 0.03 0.20" size="0.085"/>
                <geom name="chest_geom" fromto="0 -0.03 0.34 0 0.03 0.34" size="0.09"/>
                <geom name="neck_geom" fromto="0 0 0.45 0 0 0.52" size="0.045"/>
                <geom name="head_geom" type="sphere" pos="0 0 0.61" size="0.11"/>
                <!-- left arm: shoulder centre 0.20 m left of the torso axis, 0.44 m above the waist.
                     The shoulder pitch axis is tilted 45 degrees up-outward (as humanoids tilt it, e.g.
                     H1 by 15 degrees): a pitch-roll-yaw shoulder is singular when the upper arm lies
                     along the pitch axis, and human arms often point straight sideways but rarely
                     45 degrees up-outward (or down-inward, through the torso). -->
                <body name="left_shoulder_pitch_link" pos="0 0.20 0.44" quat="0.9238795325112867 0.3826834323650898 0 0">
                  <inertial pos="0 0 0" mass="0.8" diaginertia="0.001 0.001 0.001"/>
                  <joint name="left_shoulder_pitch" axis="0 1 0" range="-3.10 1.50"/>
                  <body name="left_shoulder_roll_link" pos="0 0 0" quat="0.9238795325112867 -0.3826834323650898 0 0">
                    <inertial pos="0 0 0" mass="0.6" diaginertia="0.001 0.001 0.001"/>
                    <joint name="left_shoulder_roll" axis="1 0 0" range="-0.50 3.00"/>
                    <body name="left_upper_arm" pos="0 0 0" childclass="arm">
                      <inertial pos="0 0 -0.12" mass="2.0" diaginertia="0.014 0.014 0.002"/>
                      <joint name="left_shoulder_yaw" axis="0 0 1" range="-2.80 2.80"/>
                      <!-- from 8 cm below the shoulder centre: the proximal end turns about it -->
                      <geom name="left_upper_arm_geom" fromto="0 0 -0.08 0 0 -0.23" size="0.04"/>
                      <body name="left_elbow_link" pos="0 0 -0.28">
                        <inertial pos="0 0 -0.10" mass="1.3" diaginertia="0.007 0.007 0.001"/>
                        <joint name="left_elbow" axis="0 1 0" range="-2.60 0.00"/>
                        <geom name="left_forearm_geom" fromto="0 0 -0.03 0 0 -0.20" size="0.038"/>
                        <body name="left_wrist_yaw_link" pos="0 0 -0.25">
                          <inertial pos="0 0 0" mass="0.3" diaginertia="0.0003 0.0003 0.0003"/>
                          <joint name="left_wrist_yaw" axis="0 0 1" range="-2.60 2.60"/>
                          <body name="left_wrist_pitch_link" pos="0 0 0">
                            <inertial pos="0 0 0" mass="0.2" diaginertia="0.0002 0.0002 0.0002"/>
                            <joint name="left_wrist_pitch" axis="0 1 0" range="-1.00 1.00"/>
                            <body name="left_hand" pos="0 0 0" childclass="hand">
                              <inertial pos="0 0 -0.07" mass="0.5" diaginertia="0.0010 0.0010 0.0004"/>
                              <joint name="left_wrist_roll" axis="1 0 0" range="-1.50 1.50"/>
                              <geom name="left_hand_geom" fromto="0 0 -0.04 0 0 -0.13" size="0.035"/>
                            </body>
                          </body>
                        </body>
                      </body>
                    </body>
                  </body>
                </body>
                <!-- right arm: the mirror image of the left -->
                <body name="right_shoulder_pitch_link" pos="0 -0.20 0.44" quat="0.9238795325112867 -0.3826834323650898 0 0">
                  <inertial pos="0 0 0" mass="0.8" diaginertia="0.001 0.001 0.001"/>
                  <joint name="right_shoulder_pitch" axis="0 1 0" range="-3.10 1.50"/>
                  <body name="right_shoulder_roll_link" pos="0 0 0" quat="0.9238795325112867 0.3826834323650898 0 0">
                    <inertial pos="0 0 0" mass="0.6" diaginertia="0.001 0.001 0.001"/>
                    <joint name="right_shoulder_roll" axis="1 0 0" range="-3.00 0.50"/>
                    <body name="right_upper_arm" pos="0 0 0" childclass="arm">
                      <inertial pos="0 0 -0.12" mass="2.0" diaginertia="0.014 0.014 0.002"/>
                      <joint name="right_shoulder_yaw" axis="0 0 1" range="-2.80 2.80"/>
                      <!-- from 8 cm below the shoulder centre: the proximal end turns about it -->
                      <geom name="right_upper_arm_geom" fromto="0 0 -0.08 0 0 -0.23" size="0.04"/>
                      <body name="right_elbow_link" pos="0 0 -0.28">
                        <inertial pos="0 0 -0.10" mass="1.3" diaginertia="0.007 0.007 0.001"/>
                        <joint name="right_elbow" axis="0 1 0" range="-2.60 0.00"/>
                        <geom name="right_forearm_geom" fromto="0 0 -0.03 0 0 -0.20" size="0.038"/>
                        <body name="right_wrist_yaw_link" pos="0 0 -0.25">
                          <inertial pos="0 0 0" mass="0.3" diaginertia="0.0003 0.0003 0.0003"/>
                          <joint name="right_wrist_yaw" axis="0 0 1" range="-2.60 2.60"/>
                          <body name="right_wrist_pitch_link" pos="0 0 0">
                            <inertial pos="0 0 0" mass="0.2" diaginertia="0.0002 0.0002 0.0002"/>
                            <joint name="right_wrist_pitch" axis="0 1 0" range="-1.00 1.00"/>
                            <body name="right_hand" pos="0 0 0" childclass="hand">
                              <inertial pos="0 0 -0.07" mass="0.5" diaginertia="0.0010 0.0010 0.0004"/>
                              <joint name="right_wrist_roll" axis="1 0 0" range="-1.50 1.50"/>
                              <geom name="right_hand_geom" fromto="0 0 -0.04 0 0 -0.13" size="0.035"/>
                            </body>
                          </body>
                        </body>
                      </body>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <!-- The wrist's yaw and pitch links are massless and geom-free, so the forearm and the hand are not
       parent and child for MuJoCo's own adjacency filter although they meet at one joint: exclude them. -->
  <contact>
    <exclude body1="left_elbow_link" body2="left_hand"/>
    <exclude body1="right_elbow_link" body2="right_hand"/>
  </contact>

  <actuator>
    <position name="hip_pitch" joint="hip_pitch" kp="1500" kv="80" forcerange="-300 300"/>
    <position name="waist_yaw" joint="waist_yaw" kp="800" kv="50" forcerange="-150 150"/>
    <position name="waist_roll" joint="waist_roll" kp="1200" kv="60" forcerange="-200 200"/>
    <position name="waist_pitch" joint="waist_pitch" kp="1200" kv="60" forcerange="-200 200"/>
    <position name="left_shoulder_pitch" joint="left_shoulder_pitch" forcerange="-60 60"/>
    <position name="left_shoulder_roll" joint="left_shoulder_roll" forcerange="-60 60"/>
    <position name="left_shoulder_yaw" joint="left_shoulder_yaw" kp="250" kv="10" forcerange="-30 30"/>
    <position name="left_elbow" joint="left_elbow" kp="300" kv="12" forcerange="-40 40"/>
    <position name="left_wrist_yaw" joint="left_wrist_yaw" kp="80" kv="3" forcerange="-12 12"/>
    <position name="left_wrist_pitch" joint="left_wrist_pitch" kp="80" kv="3" forcerange="-12 12"/>
    <position name="left_wrist_roll" joint="left_wrist_roll" kp="80" kv="3" forcerange="-12 12"/>
    <position name="right_shoulder_pitch" joint="right_shoulder_pitch" forcerange="-60 60"/>
    <position name="right_shoulder_roll" joint="right_shoulder_roll" forcerange="-60 60"/>
    <position name="right_shoulder_yaw" joint="right_shoulder_yaw" kp="250" kv="10" forcerange="-30 30"/>
    <position name="right_elbow" joint="right_elbow" kp="300" kv="12" forcerange="-40 40"/>
    <position name="right_wrist_yaw" joint="right_wrist_yaw" kp="80" kv="3" forcerange="-12 12"/>
    <position name="right_wrist_pitch" joint="right_wrist_pitch" kp="80" kv="3" forcerange="-12 12"/>
    <position name="right_wrist_roll" joint="right_wrist_roll" kp="80" kv="3" forcerange="-12 12"/>
  </actuator>
</mujoco>
