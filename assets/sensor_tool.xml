<!--
  The capacitive sensing tool held in the PR2 gripper.

  The root body's frame is the gripper tool frame (a scene attaches it at the site
  r_gripper_tool_frame). The tool is held with no relative rotation: the tool's x is the
  gripper's x (out of the fingers, the direction of travel along the limb) and its z is the
  gripper's z. The electrodes are on the underside, so with the gripper level and pointing
  along the limb the sensing face looks down at the limb.

  Chain: gripper -> tool_handle (held between the fingers) -> ATI-style 6-axis F/T sensor
  (site ft_sensor, axes parallel to the sensor frame) -> sensor_tool: bracket, 115 x 85 x 5 mm
  plate, six 30 x 30 x 1 mm copper electrodes and the site `sensor`.

  Sensor frame (site `sensor`, 0.17 m ahead of and 0.06 m below the gripper tool frame):
  origin at the centre of the electrode face, sensing face along -z, x the 3-electrode axis,
  y the 2-electrode axis. Electrodes electrode_0..5 are row-major: row 0 at y = +27.5 mm,
  columns at x = -42.5, 0, +42.5 mm.

  Attachments (a scene keeps at most one):
  - sleeve: the opening of a hospital-gown sleeve, a ring of radius 0.11 m in the sensor y-z
    plane, 0.045 m behind and 0.09 m below the sensor origin, so that a limb followed at 5 cm
    passes through it and the hand is in the sleeve at the start (the sensor 5 cm above the
    hand's centre puts the opening across the hand, 3 cm short of its distal cap's centre).
    The fabric is not simulated: the ring's capsules do not collide; capsim.trial.Sleeve asks
    whether the limb fits through a loop of the opening's perimeter held at the ring's top
    (site sleeve_opening, whose x axis is the ring's normal).
  - washcloth: the carrier body (at the sensor site) of the folded wet terry washcloth, a
    16.5 x 16.5 cm, 12 mm thick MuJoCo flex that capsim/world/washcloth.py attaches under the
    plate in a bathing scene (its vertices within the plate's footprint are connected to this
    body, the rest overhang and drape); the F/T sensor feels what the attachments transmit.
    That module gives every number's source.
-->
<mujoco model="sensor_tool">
  <compiler angle="radian" autolimits="true"/>

  <default>
    <default class="tool">
      <geom contype="1" conaffinity="2" condim="3" friction="0.5 0.005 0.0001" rgba="0.2 0.2 0.25 1"/>
      <default class="electrode">
        <geom type="box" size="0.015 0.015 0.0005" rgba="0.85 0.5 0.2 1"/>
      </default>
      <default class="sleeve">
        <geom type="capsule" size="0.006" contype="0" conaffinity="0" group="2" mass="0" rgba="0.55 0.75 0.9 1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="tool_handle" childclass="tool" gravcomp="1">
      <inertial pos="0.005 0 0" mass="0.15" diaginertia="0.00002 0.00007 0.00007"/>
      <geom name="tool_handle" type="box" size="0.035 0.0105 0.015" pos="0.005 0 0"/>

      <body name="sensor_tool" pos="0.04 0 0" gravcomp="1">
        <site name="ft_sensor" size="0.005" rgba="0 1 0 1"/>
        <inertial pos="0.1 0 -0.04" mass="0.35" diaginertia="0.0003 0.0006 0.0008"/>
        <geom name="ft_sensor" type="cylinder" fromto="0 0 0 0.016 0 0" size="0.0225" rgba="0.6 0.6 0.6 1"/>
        <geom name="tool_bracket" type="box" size="0.035 0.012 0.008" pos="0.05 0 0"/>
        <geom name="tool_post" type="box" size="0.008 0.012 0.024" pos="0.085 0 -0.03"/>
        <geom name="sensor_plate" type="box" size="0.0575 0.0425 0.0025" pos="0.13 0 -0.0565" rgba="0.9 0.9 0.85 1"/>
        <geom name="electrode_0" class="electrode" pos="0.0875 0.0275 -0.0595"/>
        <geom name="electrode_1" class="electrode" pos="0.13 0.0275 -0.0595"/>
        <geom name="electrode_2" class="electrode" pos="0.1725 0.0275 -0.0595"/>
        <geom name="electrode_3" class="electrode" pos="0.0875 -0.0275 -0.0595"/>
        <geom name="electrode_4" class="electrode" pos="0.13 -0.0275 -0.0595"/>
        <geom name="electrode_5" class="electrode" pos="0.1725 -0.0275 -0.0595"/>
        <site name="sensor" pos="0.13 0 -0.06" size="0.005" rgba="0 0 1 1"/>

        <body name="washcloth" pos="0.13 0 -0.06">
          <!-- the cloth is a flex that capsim.world.washcloth attaches here; the numbers and their sources are there -->
          <inertial pos="0 0 0" mass="1e-6" diaginertia="1e-12 1e-12 1e-12"/>
        </body>

        <body name="sleeve" pos="0.085 0 -0.15" gravcomp="1">
          <inertial pos="0 0 0" mass="0.05" diaginertia="0.0003 0.0003 0.0003"/>
          <site name="sleeve_opening" size="0.005" rgba="0.55 0.75 0.9 1"/>
          <geom name="sleeve_0" class="sleeve" fromto="0 0.1100 0.0000 0 0.0953 0.0550"/>
          <geom name="sleeve_1" class="sleeve" fromto="0 0.0953 0.0550 0 0.0550 0.0953"/>
          <geom name="sleeve_2" class="sleeve" fromto="0 0.0550 0.0953 0 0.0000 0.1100"/>
          <geom name="sleeve_3" class="sleeve" fromto="0 0.0000 0.1100 0 -0.0550 0.0953"/>
          <geom name="sleeve_4" class="sleeve" fromto="0 -0.0550 0.0953 0 -0.0953 0.0550"/>
          <geom name="sleeve_5" class="sleeve" fromto="0 -0.0953 0.0550 0 -0.1100 0.0000"/>
          <geom name="sleeve_6" class="sleeve" fromto="0 -0.1100 0.0000 0 -0.0953 -0.0550"/>
          <geom name="sleeve_7" class="sleeve" fromto="0 -0.0953 -0.0550 0 -0.0550 -0.0953"/>
          <geom name="sleeve_8" class="sleeve" fromto="0 -0.0550 -0.0953 0 0.0000 -0.1100"/>
          <geom name="sleeve_9" class="sleeve" fromto="0 0.0000 -0.1100 0 0.0550 -0.0953"/>
          <geom name="sleeve_10" class="sleeve" fromto="0 0.0550 -0.0953 0 0.0953 -0.0550"/>
          <geom name="sleeve_11" class="sleeve" fromto="0 0.0953 -0.0550 0 0.1100 0.0000"/>
        </body>
      </body>
    </body>
  </worldbody>

  <sensor>
    <force name="ft_force" site="ft_sensor"/>
    <torque name="ft_torque" site="ft_sensor"/>
  </sensor>
</mujoco>
