<!-- motionc test robot: a small humanoid made up for `robot init` (names unlike the shared robots,
     3-DOF spine, arms straight out sideways at q = 0, 2 fingers per hand, no keyframe). -->
<mujoco model="tiny_humanoid">
  <compiler angle="radian"/>
  <default><joint damping="1" armature="0.01"/><geom density="500"/></default>
  <worldbody>
    <geom name="floor" type="plane" size="3 3 0.1"/>
    <body name="TrunkBase" pos="0 0 0.92">
      <freejoint name="root"/>
      <geom type="box" size="0.08 0.12 0.06"/>
      <body name="LThigh" pos="0 0.1 -0.05"><joint name="LLeg1" axis="0 0 1" range="-0.5 0.5"/><joint name="LLeg2" axis="1 0 0" range="-0.5 0.5"/><joint name="LLeg3" axis="0 1 0" range="-2.0 0.8"/><geom type="capsule" fromto="0 0 0 0 0 -0.4" size="0.05"/>
          <body name="LShin" pos="0 0 -0.4"><joint name="LLeg4" axis="0 1 0" range="0 2.4"/>
            <geom type="capsule" fromto="0 0 0 0 0 -0.4" size="0.04"/>
            <body name="LFoot" pos="0 0 -0.4"><joint name="LLeg5" axis="0 1 0" range="-0.8 0.8"/>
              <joint name="LLeg6" axis="1 0 0" range="-0.4 0.4"/>
              <geom type="box" size="0.1 0.04 0.02" pos="0.04 0 -0.03"/></body></body></body>
      <body name="RThigh" pos="0 -0.1 -0.05"><joint name="RLeg1" axis="0 0 1" range="-0.5 0.5"/><joint name="RLeg2" axis="1 0 0" range="-0.5 0.5"/><joint name="RLeg3" axis="0 1 0" range="-2.0 0.8"/><geom type="capsule" fromto="0 0 0 0 0 -0.4" size="0.05"/>
          <body name="RShin" pos="0 0 -0.4"><joint name="RLeg4" axis="0 1 0" range="0 2.4"/>
            <geom type="capsule" fromto="0 0 0 0 0 -0.4" size="0.04"/>
            <body name="RFoot" pos="0 0 -0.4"><joint name="RLeg5" axis="0 1 0" range="-0.8 0.8"/>
              <joint name="RLeg6" axis="1 0 0" range="-0.4 0.4"/>
              <geom type="box" size="0.1 0.04 0.02" pos="0.04 0 -0.03"/></body></body></body>
      <body name="SpineA" pos="0 0 0.1">
        <joint name="SpineZ" axis="0 0 1" range="-0.8 0.8"/>
        <geom type="sphere" size="0.05"/>
        <body name="SpineB"><joint name="SpineY" axis="0 1 0" range="-0.3 0.8"/><geom type="sphere" size="0.05"/>
          <body name="Chest"><joint name="SpineX" axis="1 0 0" range="-0.3 0.3"/>
            <geom type="box" size="0.08 0.14 0.15" pos="0 0 0.15"/>
            <body name="Head" pos="0 0 0.35"><joint name="NeckYaw" axis="0 0 1" range="-1 1"/>
              <geom type="sphere" size="0.09"/></body>
            
        <body name="LClavicle" pos="0 0.18 0.2">
          <geom type="sphere" size="0.04"/>
          <joint name="LArm1" axis="0 1 0" range="-3.0 1.2"/>
          <body name="LShoulderLink" pos="0 0 0">
            <joint name="LArm2" axis="1 0 0" range="-2.0 0.5"/>
            <geom type="sphere" size="0.02"/>
            <body name="LUpperArm" pos="0 0 0">
              <joint name="LArm3" axis="0 1 0" range="-2.5 2.5"/>
              <geom type="capsule" fromto="0 0 0 0 0.28 0" size="0.035"/>
              <body name="LForeArm" pos="0 0.28 0">
                <joint name="LArm4" axis="0 0 -1" range="0 2.5" actuatorfrcrange="-30 30"/>
                <geom type="capsule" fromto="0 0 0 0 0.25 0" size="0.03"/>
                <body name="LWristA" pos="0 0.25 0">
                  <joint name="LArm5" axis="0 1 0" range="-2.0 2.0"/>
                  <geom type="sphere" size="0.02"/>
                  <body name="LWristB">
                    <joint name="LArm6" axis="0 0 1" range="-1.0 1.0"/>
                    <geom type="sphere" size="0.02"/>
                    <body name="LPalm">
                      <joint name="LArm7" axis="1 0 0" range="-0.8 0.8"/>
                      <geom type="box" size="0.02 0.04 0.01" pos="0 0.05 0"/>
                      <body name="LThumb" pos="0.02 0.03 0">
                        <joint name="LThumbJ" axis="0 0 1" range="0 1"/>
                        <geom type="capsule" fromto="0 0 0 0.03 0 0" size="0.008"/>
                      </body>
                      <body name="LIndexF" pos="0 0.09 0">
                        <joint name="LIndexJ" axis="1 0 0" range="0 1.5"/>
                        <geom type="capsule" fromto="0 0 0 0 0.04 0" size="0.008"/>
                      </body>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
            
        <body name="RClavicle" pos="0 -0.18 0.2">
          <geom type="sphere" size="0.04"/>
          <joint name="RArm1" axis="0 1 0" range="-3.0 1.2"/>
          <body name="RShoulderLink" pos="0 0 0">
            <joint name="RArm2" axis="1 0 0" range="-0.5 2.0"/>
            <geom type="sphere" size="0.02"/>
            <body name="RUpperArm" pos="0 0 0">
              <joint name="RArm3" axis="0 1 0" range="-2.5 2.5"/>
              <geom type="capsule" fromto="0 0 0 0 -0.28 0" size="0.035"/>
              <body name="RForeArm" pos="0 -0.28 0">
                <joint name="RArm4" axis="0 0 1" range="0 2.5" actuatorfrcrange="-30 30"/>
                <geom type="capsule" fromto="0 0 0 0 -0.25 0" size="0.03"/>
                <body name="RWristA" pos="0 -0.25 0">
                  <joint name="RArm5" axis="0 1 0" range="-2.0 2.0"/>
                  <geom type="sphere" size="0.02"/>
                  <body name="RWristB">
                    <joint name="RArm6" axis="0 0 1" range="-1.0 1.0"/>
                    <geom type="sphere" size="0.02"/>
                    <body name="RPalm">
                      <joint name="RArm7" axis="1 0 0" range="-0.8 0.8"/>
                      <geom type="box" size="0.02 0.04 0.01" pos="0 -0.05 0"/>
                      <body name="RThumb" pos="0.02 -0.03 0">
                        <joint name="RThumbJ" axis="0 0 1" range="0 1"/>
                        <geom type="capsule" fromto="0 0 0 0.03 0 0" size="0.008"/>
                      </body>
                      <body name="RIndexF" pos="0 -0.09 0">
                        <joint name="RIndexJ" axis="1 0 0" range="0 1.5"/>
                        <geom type="capsule" fromto="0 0 0 0 -0.04 0" size="0.008"/>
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
  <actuator>
    <motor joint="LArm1" forcelimited="true" forcerange="-40 40" gear="2"/>
    <motor joint="RArm1" forcelimited="true" forcerange="-40 40" gear="2"/>
    <position joint="LArm2" kp="100" forcelimited="true" forcerange="-60 60"/>
    <position joint="RArm2" kp="100" forcelimited="true" forcerange="-60 60"/>
  </actuator>
</mujoco>
