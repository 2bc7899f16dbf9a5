<!--
  PR2-style right arm on a fixed base and torso.

  Kinematics follow the public PR2 description (pr2_description, right arm):

    joint                    origin from parent            axis  limits (rad)
    r_shoulder_pan_joint     torso_lift_link + (0,-0.188,0) z    [-2.2854, 0.7146]
    r_shoulder_lift_joint    (0.1, 0, 0)                     y    [-0.5236, 1.3963]
    r_upper_arm_roll_joint   (0, 0, 0)                       x    [-3.9, 0.8]
    r_elbow_flex_joint       (0.4, 0, 0)                     y    [-2.3213, 0]
    r_forearm_roll_joint     (0, 0, 0)                       x    continuous
    r_wrist_flex_joint       (0.321, 0, 0)                   y    [-2.18, 0]
    r_wrist_roll_joint       (0, 0, 0)                       x    continuous
    r_gripper_tool_frame     (0.18, 0, 0) beyond the wrist roll origin

  Frames: the world frame is the PR2 base_footprint (on the floor, x forward, z up).
  base_link is 0.051 m above the floor and torso_lift_link is base_link + (-0.05, 0, 0.739675)
  plus the torso lift, so the shoulder-pan axis is at 0.790675 m + lift above the floor.
  The torso lift is not a joint here: the torso is held at a fixed height during a trial.
  This file holds it at lift = 0 (shoulder-pan axis 0.790675 m above the floor); a scene sets
  its own lift by moving the torso_lift_link body.

  Links that the PR2 description splits around a fixed joint are merged into the body that
  carries the moving joint (r_upper_arm_link holds r_upper_arm_roll_joint, r_forearm_link holds
  r_forearm_roll_joint, r_gripper_palm_link holds r_wrist_roll_joint); masses and centres of
  mass are those of the PR2 links, inertias are diagonal approximations of the same order.

  Dynamics: joint damping of the PR2 description's order (10 N m s/rad on the three shoulder
  joints, 1 at the elbow and forearm roll, 0.5 at the wrist), rotor armature, compliant
  low-gain position actuators (kp 150 / 80 / 30 N m/rad at shoulder / elbow / wrist, so a few
  newtons at the tool deflect it by centimetres; effort limits 30 N m shoulder, elbow and
  forearm roll, 10 N m wrist), and gravity compensation on every link, standing in for the
  PR2's passive spring counterbalance. These actuator gains are the gain set "soft-pd" of
  capsim.robot.ARM_GAINS; capsim.control.Controller loads the set a trial names (the lab's
  PR2 gain sets among them) into the actuators and adds their integral terms. Joint velocity limits (2.1-3.6 rad/s) are not an MJCF
  attribute; capsim.control enforces them.

  Collision bits: robot geoms contype=1 conaffinity=2, so they touch human limbs
  (contype=2 conaffinity=1) but not each other.
-->
<mujoco model="pr2_right_arm">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast"/>

  <default>
    <default class="pr2">
      <geom contype="1" conaffinity="2" condim="3" friction="0.5 0.005 0.0001" rgba="0.85 0.85 0.85 1"/>
      <joint armature="0.02" damping="1"/>
      <position forcelimited="true"/>
      <default class="shoulder">
        <joint damping="10"/>
        <position kp="150" kv="10" forcerange="-30 30"/>
      </default>
      <default class="elbow">
        <joint damping="1"/>
        <position kp="80" kv="5" forcerange="-30 30"/>
      </default>
      <default class="wrist">
        <joint damping="0.5" armature="0.01"/>
        <position kp="30" kv="1.5" forcerange="-10 10"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="base_link" pos="0 0 0.051" childclass="pr2">
      <geom name="base" type="box" size="0.334 0.334 0.13" pos="0 0 0.13" rgba="0.3 0.3 0.3 1"/>
      <geom name="torso_column" type="box" size="0.1 0.12 0.35" pos="-0.15 0 0.61" rgba="0.3 0.3 0.3 1"/>
      <body name="torso_lift_link" pos="-0.05 0 0.739675">
        <inertial pos="-0.1 0 -0.0885" mass="36.449" diaginertia="2.77 2.51 0.54"/>
        <geom name="torso_lift" type="box" size="0.13 0.3 0.1" pos="-0.15 0 0.05"/>

        <body name="r_shoulder_pan_link" pos="0 -0.188 0" gravcomp="1">
          <inertial pos="-0.001201 0.024513 -0.098231" mass="25.799322" diaginertia="0.866 0.874 0.273"/>
          <joint name="r_shoulder_pan_joint" class="shoulder" axis="0 0 1" range="-2.2854 0.7146"/>
          <geom name="r_shoulder_pan" type="capsule" fromto="0 0 -0.25 0 0 0.02" size="0.1"/>

          <body name="r_shoulder_lift_link" pos="0.1 0 0" gravcomp="1">
            <inertial pos="0.02195 -0.02664 -0.03127" mass="2.74988" diaginertia="0.0211 0.0211 0.0197"/>
            <joint name="r_shoulder_lift_joint" class="shoulder" axis="0 1 0" range="-0.5236 1.3963"/>
            <geom name="r_shoulder_lift" type="sphere" size="0.09"/>

            <body name="r_upper_arm_link" gravcomp="1">
              <inertial pos="0.21398 -0.01621 -0.0002" mass="6.11769" diaginertia="0.0154 0.0747 0.0760"/>
              <joint name="r_upper_arm_roll_joint" class="shoulder" axis="1 0 0" range="-3.9 0.8"/>
              <geom name="r_upper_arm" type="capsule" fromto="0.09 0 0 0.34 0 0" size="0.06"/>

              <body name="r_elbow_flex_link" pos="0.4 0 0" gravcomp="1">
                <inertial pos="0.01014 0.00032 -0.01211" mass="1.90327" diaginertia="0.0035 0.0044 0.0036"/>
                <joint name="r_elbow_flex_joint" class="elbow" axis="0 1 0" range="-2.3213 0"/>
                <geom name="r_elbow_flex" type="sphere" size="0.06"/>

                <body name="r_forearm_link" gravcomp="1">
                  <inertial pos="0.18791 -0.00017 -0.00912" mass="2.67968" diaginertia="0.0036 0.0150 0.0165"/>
                  <joint name="r_forearm_roll_joint" class="elbow" axis="1 0 0"/>
                  <geom name="r_forearm" type="capsule" fromto="0.07 0 0 0.27 0 0" size="0.05"/>

                  <body name="r_wrist_flex_link" pos="0.321 0 0" gravcomp="1">
                    <inertial pos="-0.00157 0 -0.00075" mass="0.61402" diaginertia="0.00066 0.00066 0.00066"/>
                    <joint name="r_wrist_flex_joint" class="wrist" axis="0 1 0" range="-2.18 0"/>
                    <geom name="r_wrist_flex" type="sphere" size="0.035"/>

                    <body name="r_gripper_palm_link" gravcomp="1">
                      <inertial pos="0.08 0 0" mass="1.2" diaginertia="0.0012 0.0020 0.0020"/>
                      <joint name="r_wrist_roll_joint" class="wrist" axis="1 0 0"/>
                      <geom name="r_gripper_palm" type="box" size="0.05 0.04 0.03" pos="0.08 0 0"/>
                      <geom name="r_gripper_l_finger" type="box" size="0.025 0.008 0.012" pos="0.155 0.019 0"/>
                      <geom name="r_gripper_r_finger" type="box" size="0.025 0.008 0.012" pos="0.155 -0.019 0"/>
                      <site name="r_gripper_tool_frame" pos="0.18 0 0" size="0.01" rgba="1 0 0 1"/>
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
    <position name="r_shoulder_pan" class="shoulder" joint="r_shoulder_pan_joint" ctrlrange="-2.2854 0.7146"/>
    <position name="r_shoulder_lift" class="shoulder" joint="r_shoulder_lift_joint" ctrlrange="-0.5236 1.3963"/>
    <position name="r_upper_arm_roll" class="shoulder" joint="r_upper_arm_roll_joint" ctrlrange="-3.9 0.8"/>
    <position name="r_elbow_flex" class="elbow" joint="r_elbow_flex_joint" ctrlrange="-2.3213 0"/>
    <position name="r_forearm_roll" class="elbow" joint="r_forearm_roll_joint"/>
    <position name="r_wrist_flex" class="wrist" joint="r_wrist_flex_joint" ctrlrange="-2.18 0"/>
    <position name="r_wrist_roll" class="wrist" joint="r_wrist_roll_joint"/>
  </actuator>
</mujoco>
