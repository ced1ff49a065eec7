<!-- A small dual 7-DoF arm robot used by the kinematics / IK / collision tests (not the project's robot).
     Deliberately awkward for a kinematics extractor: a rotated shoulder body, joint anchors away from the
     body origin, a joint with ref (qpos0 != 0), a tip site with its own rotation, and a finger joint
     below the tip body that is not part of the chain. -->
<mujoco model="test_dual_arm">
  <compiler angle="radian"/>
  <option timestep="0.002"/>
  <default>
    <geom contype="1" conaffinity="1" rgba="0.7 0.7 0.75 1"/>
    <joint damping="1"/>
  </default>
  <worldbody>
    <geom name="table" type="box" pos="0.6 0 0.72" size="0.3 0.6 0.03" rgba="0.6 0.45 0.3 1"/>
    <body name="torso" pos="0 0 1.0">
      <geom name="torso" type="box" size="0.1 0.16 0.3"/>
      <geom name="head" type="sphere" pos="0 0 0.42" size="0.1"/>
      <!-- left arm -->
      <body name="l_shoulder" pos="0 0.22 0.25" quat="0.9659258 0.2588190 0 0">
        <joint name="l_j1" type="hinge" axis="0 1 0" range="-3.0 1.2"/>
        <geom name="l_shoulder" type="sphere" size="0.035"/>
        <body name="l_upper0" pos="0 0.02 0">
          <joint name="l_j2" type="hinge" axis="1 0 0" range="-0.2 2.4" pos="0 -0.02 0"/>
          <inertial pos="0 0 0" mass="0.2" diaginertia="2e-4 2e-4 2e-4"/>
          <body name="l_upper">
            <joint name="l_j3" type="hinge" axis="0 0 1" range="-2.0 2.0" ref="0.3"/>
            <geom name="l_upper" type="capsule" fromto="0 0 -0.09 0 0 -0.28" size="0.045"/>
            <body name="l_fore" pos="0 0 -0.30">
              <joint name="l_j4" type="hinge" axis="0 1 0" range="-2.4 0.0"/>
              <geom name="l_fore" type="capsule" fromto="0 0 -0.04 0 0 -0.24" size="0.04"/>
              <body name="l_wrist0" pos="0 0 -0.12">
                <joint name="l_j5" type="hinge" axis="0 0 1" range="-2.0 2.0"/>
                <inertial pos="0 0 0" mass="0.2" diaginertia="2e-4 2e-4 2e-4"/>
                <body name="l_wrist" pos="0 0 -0.15" euler="0 0 0.4">
                  <joint name="l_j6" type="hinge" axis="0 1 0" range="-1.2 1.2"/>
                  <inertial pos="0 0 0" mass="0.2" diaginertia="2e-4 2e-4 2e-4"/>
                  <joint name="l_j7" type="hinge" axis="1 0 0" range="-0.8 0.8"/>
                  <body name="l_hand" pos="0 0 -0.04">
                    <geom name="l_palm" type="box" pos="0 0 -0.05" size="0.04 0.015 0.05"/>
                    <site name="l_tip" pos="0.01 0 -0.11" euler="0.3 3.0 -0.2"/>
                    <body name="l_finger" pos="0.03 0 -0.1">
                      <joint name="l_finger" type="hinge" axis="0 1 0" range="0 1.2"/>
                      <geom name="l_finger" type="capsule" fromto="0 0 0 0 0 -0.05" size="0.01"/>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
      <!-- right arm (mirror image) -->
      <body name="r_shoulder" pos="0 -0.22 0.25" quat="0.9659258 -0.2588190 0 0">
        <joint name="r_j1" type="hinge" axis="0 1 0" range="-3.0 1.2"/>
        <geom name="r_shoulder" type="sphere" size="0.035"/>
        <body name="r_upper0" pos="0 -0.02 0">
          <joint name="r_j2" type="hinge" axis="1 0 0" range="-2.4 0.2" pos="0 0.02 0"/>
          <inertial pos="0 0 0" mass="0.2" diaginertia="2e-4 2e-4 2e-4"/>
          <body name="r_upper">
            <joint name="r_j3" type="hinge" axis="0 0 1" range="-2.0 2.0" ref="-0.3"/>
            <geom name="r_upper" type="capsule" fromto="0 0 -0.09 0 0 -0.28" size="0.045"/>
            <body name="r_fore" pos="0 0 -0.30">
              <joint name="r_j4" type="hinge" axis="0 1 0" range="-2.4 0.0"/>
              <geom name="r_fore" type="capsule" fromto="0 0 -0.04 0 0 -0.24" size="0.04"/>
              <body name="r_wrist0" pos="0 0 -0.12">
                <joint name="r_j5" type="hinge" axis="0 0 1" range="-2.0 2.0"/>
                <inertial pos="0 0 0" mass="0.2" diaginertia="2e-4 2e-4 2e-4"/>
                <body name="r_wrist" pos="0 0 -0.15" euler="0 0 -0.4">
                  <joint name="r_j6" type="hinge" axis="0 1 0" range="-1.2 1.2"/>
                  <inertial pos="0 0 0" mass="0.2" diaginertia="2e-4 2e-4 2e-4"/>
                  <joint name="r_j7" type="hinge" axis="1 0 0" range="-0.8 0.8"/>
                  <body name="r_hand" pos="0 0 -0.04">
                    <geom name="r_palm" type="box" pos="0 0 -0.05" size="0.04 0.015 0.05"/>
                    <site name="r_tip" pos="0.01 0 -0.11" euler="-0.3 3.0 0.2"/>
                    <body name="r_finger" pos="0.03 0 -0.1">
                      <joint name="r_finger" type="hinge" axis="0 1 0" range="0 1.2"/>
                      <geom name="r_finger" type="capsule" fromto="0 0 0 0 0 -0.05" size="0.01"/>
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
  <contact>
    <exclude body1="torso" body2="l_shoulder"/>
    <exclude body1="torso" body2="r_shoulder"/>
  </contact>
</mujoco>
