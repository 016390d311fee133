<!--
  F450-class quadrotor, written in the style of the MuJoCo Menagerie (cf. skydio_x2).

  Figures (SI units) for a DJI F450-class frame with 10-inch propellers:
    mass 0.468 kg, arm length 0.225 m (motor to centre), inertia
    Ixx = Iyy = 4.856e-3 kg m^2, Izz = 8.801e-3 kg m^2, thrust coefficient k = 2.980e-6 N s^2,
    drag coefficient b = 1.140e-7 N m s^2, hence the yaw reaction torque per newton of thrust
    b / k = 0.0383 m.  Source: T. Luukkonen, "Modelling and control of quadcopter",
    Aalto University, 2011, Table 1 (values after Bresciani, 2008).
  Thrust limit: 3.5 N per rotor (thrust-to-weight 3.05), typical of 2212 920 kV motors with
    10x4.5 propellers on 3S; enough for the paper's 6 m/s cruise and agile turns.
  Footprint: rotor centres at (+-0.159, +-0.159), propeller radius 0.127 m, so the drone spans
    0.57 m: a 1 m opening is a real constraint.

  Conventions (shared with the Skydio X2 model): one body with a free joint, four `motor`
  actuators on the rotor sites with gear = (0 0 1 0 0 +-k): thrust along the rotor axis plus
  the reaction torque. Rotor 1 front-right and 3 rear-left spin counter-clockwise.
-->
<mujoco model="f450">
  <compiler autolimits="true" angle="radian"/>
  <option timestep="0.002" density="0" viscosity="0"/>

  <default>
    <default class="f450">
      <default class="visual">
        <geom group="2" type="mesh" contype="0" conaffinity="0" density="0"/>
      </default>
      <default class="collision">
        <geom group="3" density="0" contype="1" conaffinity="1" condim="3" friction="0.6"/>
      </default>
      <default class="rotor">
        <site type="cylinder" size="0.127 0.004" rgba="0.2 0.2 0.2 0.25" group="2"/>
      </default>
      <default class="thrust">
        <motor ctrlrange="0 3.5"/>
      </default>
    </default>
  </default>

  <asset>
    <material name="frame" rgba="0.12 0.12 0.14 1"/>
    <material name="arm_front" rgba="0.85 0.15 0.12 1"/>
    <material name="arm_back" rgba="0.9 0.9 0.92 1"/>
    <material name="prop" rgba="0.15 0.15 0.15 0.6"/>
  </asset>

  <worldbody>
    <body name="f450" pos="0 0 0.1" childclass="f450">
      <freejoint name="root"/>
      <inertial pos="0 0 0" mass="0.468" diaginertia="4.856e-3 4.856e-3 8.801e-3"/>
      <geom name="plate" class="visual" type="box" size="0.07 0.07 0.02" material="frame"/>
      <geom name="arm_fr" class="visual" type="capsule" fromto="0 0 0 0.159 -0.159 0" size="0.012" material="arm_front"/>
      <geom name="arm_fl" class="visual" type="capsule" fromto="0 0 0 0.159 0.159 0" size="0.012" material="arm_front"/>
      <geom name="arm_bl" class="visual" type="capsule" fromto="0 0 0 -0.159 0.159 0" size="0.012" material="arm_back"/>
      <geom name="arm_br" class="visual" type="capsule" fromto="0 0 0 -0.159 -0.159 0" size="0.012" material="arm_back"/>
      <geom name="prop_fr" class="visual" type="cylinder" pos="0.159 -0.159 0.025" size="0.127 0.003" material="prop"/>
      <geom name="prop_fl" class="visual" type="cylinder" pos="0.159 0.159 0.025" size="0.127 0.003" material="prop"/>
      <geom name="prop_bl" class="visual" type="cylinder" pos="-0.159 0.159 0.025" size="0.127 0.003" material="prop"/>
      <geom name="prop_br" class="visual" type="cylinder" pos="-0.159 -0.159 0.025" size="0.127 0.003" material="prop"/>
      <geom name="hull" class="collision" type="box" size="0.285 0.285 0.035" pos="0 0 0.005"/>
      <geom name="legs" class="collision" type="box" size="0.08 0.08 0.03" pos="0 0 -0.05"/>
      <site name="imu" pos="0 0 0"/>
      <site name="rotor1" class="rotor" pos="0.159 -0.159 0.025"/>
      <site name="rotor2" class="rotor" pos="0.159 0.159 0.025"/>
      <site name="rotor3" class="rotor" pos="-0.159 0.159 0.025"/>
      <site name="rotor4" class="rotor" pos="-0.159 -0.159 0.025"/>
    </body>
  </worldbody>

  <actuator>
    <motor name="thrust1" class="thrust" site="rotor1" gear="0 0 1 0 0 0.0383"/>
    <motor name="thrust2" class="thrust" site="rotor2" gear="0 0 1 0 0 -0.0383"/>
    <motor name="thrust3" class="thrust" site="rotor3" gear="0 0 1 0 0 0.0383"/>
    <motor name="thrust4" class="thrust" site="rotor4" gear="0 0 1 0 0 -0.0383"/>
  </actuator>

  <sensor>
    <gyro name="body_gyro" site="imu"/>
    <accelerometer name="body_linacc" site="imu"/>
  </sensor>

  <keyframe>
    <key name="hover" qpos="0 0 0.1 1 0 0 0" ctrl="1.14777 1.14777 1.14777 1.14777"/>
  </keyframe>
</mujoco>
