<!--
  Crazyflie-2.x-class nano quadrotor, written in the style of the MuJoCo Menagerie (cf.
  bitcraze_crazyflie_2/cf2.xml), in its thrust-and-moments convention: one site `actuation` at
  the centre of mass carries a collective-thrust motor (gear 0 0 1 0 0 0) and three pure-moment
  motors; the four rotor sites mark where the thrust comes from (drawn, not actuated).

  Figures (SI units) and where each comes from:
    mass 0.028 kg and inertia diag(16.6e-6, 16.6e-6, 29.3e-6) kg m^2: J. Foerster, "System
      Identification of the Crazyflie 2.0 Nano Quadrocopter", BSc thesis, ETH Zurich, 2015 (the
      same values are RotorS' crazyflie2 model's: 1.657e-5, 1.666e-5, 2.926e-5). Bitcraze lists
      27 g for the bare Crazyflie 2.1; 28 g is with the mocap markers most labs add.
    arm 46 mm from motor axis to centre (92 mm motor to motor along the diagonal): Foerster 2015
      and Bitcraze's datasheet (92 x 92 x 29 mm). In the X layout that puts the rotors at
      (+-0.0325, +-0.0325) m: 46 / sqrt(2) = 32.5 mm.
    propellers 46 mm across (radius 0.0231 m, as Menagerie's cf2.xml draws them).
    collective thrust 0 to 0.6 N: about 0.15 N per motor at full command, the order of the
      thrust-stand figures on Bitcraze's "PWM to thrust" page (which lists Foerster 2015). It
      varies with the battery's charge; 0.6 N is thrust-to-weight 2.2 at 0.028 kg.
    yaw moment per newton of rotor thrust 0.006 m: Foerster 2015 (RotorS: moment constant
      0.005964552 m).
  Derived here (not published figures):
    moment limits: at hover each rotor gives m g / 4 = 0.0687 N; moving two rotors up and two down
      by that much at constant collective thrust gives 4 x 0.0687 x 0.0325 = 8.9e-3 N m in roll or
      pitch and 4 x 0.0687 x 0.006 = 1.6e-3 N m in yaw. The model allows 3e-3 N m in roll and
      pitch (a third, so that a tilt command never eats the thrust) and 1e-3 N m in yaw.
    hover ctrl m g = 0.028 x 9.81 = 0.27468 N.
  Collision: one box around the rotor disks, 0.112 x 0.112 x 0.024 m (half-extent 0.056 m =
    0.0325 + 0.0231), the hull the walls and the other drones meet.
-->
<mujoco model="crazyflie">
  <compiler autolimits="true" angle="radian" inertiafromgeom="false"/>
  <option timestep="0.002" density="0" viscosity="0"/>

  <default>
    <default class="crazyflie">
      <default class="visual">
        <geom group="2" contype="0" conaffinity="0" density="0"/>
      </default>
      <default class="collision">
        <geom group="3" type="box" density="0" contype="1" conaffinity="1" condim="3" friction="0.6"/>
      </default>
      <default class="rotor">
        <site type="cylinder" size="0.0231 0.001" rgba="0.8 0.82 0.93 0.3" group="2"/>
      </default>
      <default class="moment">
        <motor ctrlrange="-1 1"/>
      </default>
      <site group="5"/>
    </default>
  </default>

  <asset>
    <material name="board" rgba="0.1 0.3 0.12 1"/>
    <material name="motor" rgba="0.1 0.1 0.1 1"/>
    <material name="front" rgba="0.85 0.15 0.12 1"/>
    <material name="prop" rgba="0.8 0.82 0.93 0.6"/>
  </asset>

  <worldbody>
    <body name="crazyflie" pos="0 0 0.1" childclass="crazyflie">
      <freejoint name="root"/>
      <inertial pos="0 0 0" mass="0.028" diaginertia="16.6e-6 16.6e-6 29.3e-6"/>
      <geom name="board" class="visual" type="box" size="0.016 0.016 0.003" material="board"/>
      <geom name="battery" class="visual" type="box" size="0.013 0.009 0.004" pos="0 0 0.007" material="motor"/>
      <geom name="arm_fr" class="visual" type="capsule" fromto="0 0 0 0.0325 -0.0325 0" size="0.002" material="front"/>
      <geom name="arm_fl" class="visual" type="capsule" fromto="0 0 0 0.0325 0.0325 0" size="0.002" material="front"/>
      <geom name="arm_bl" class="visual" type="capsule" fromto="0 0 0 -0.0325 0.0325 0" size="0.002" material="motor"/>
      <geom name="arm_br" class="visual" type="capsule" fromto="0 0 0 -0.0325 -0.0325 0" size="0.002" material="motor"/>
      <geom name="motor_fr" class="visual" type="cylinder" pos="0.0325 -0.0325 0.002" size="0.0035 0.008" material="motor"/>
      <geom name="motor_fl" class="visual" type="cylinder" pos="0.0325 0.0325 0.002" size="0.0035 0.008" material="motor"/>
      <geom name="motor_bl" class="visual" type="cylinder" pos="-0.0325 0.0325 0.002" size="0.0035 0.008" material="motor"/>
      <geom name="motor_br" class="visual" type="cylinder" pos="-0.0325 -0.0325 0.002" size="0.0035 0.008" material="motor"/>
      <geom name="prop_fr" class="visual" type="cylinder" pos="0.0325 -0.0325 0.011" size="0.0231 0.001" material="prop"/>
      <geom name="prop_fl" class="visual" type="cylinder" pos="0.0325 0.0325 0.011" size="0.0231 0.001" material="prop"/>
      <geom name="prop_bl" class="visual" type="cylinder" pos="-0.0325 0.0325 0.011" size="0.0231 0.001" material="prop"/>
      <geom name="prop_br" class="visual" type="cylinder" pos="-0.0325 -0.0325 0.011" size="0.0231 0.001" material="prop"/>
      <geom name="hull" class="collision" size="0.056 0.056 0.012" pos="0 0 0.002"/>
      <site name="imu" pos="0 0 0"/>
      <site name="actuation" type="sphere" size="0.001" pos="0 0 0"/>
      <site name="rotor1" class="rotor" pos="0.0325 -0.0325 0.011"/>
      <site name="rotor2" class="rotor" pos="0.0325 0.0325 0.011"/>
      <site name="rotor3" class="rotor" pos="-0.0325 0.0325 0.011"/>
      <site name="rotor4" class="rotor" pos="-0.0325 -0.0325 0.011"/>
    </body>
  </worldbody>

  <actuator>
    <motor name="body_thrust" class="crazyflie" site="actuation" gear="0 0 1 0 0 0" ctrlrange="0 0.6"/>
    <motor name="x_moment" class="moment" site="actuation" gear="0 0 0 -3e-3 0 0"/>
    <motor name="y_moment" class="moment" site="actuation" gear="0 0 0 0 -3e-3 0"/>
    <motor name="z_moment" class="moment" site="actuation" gear="0 0 0 0 0 -1e-3"/>
  </actuator>

  <sensor>
    <gyro name="body_gyro" site="imu"/>
    <accelerometer name="body_linacc" site="imu"/>
  </sensor>

  <keyframe>
    <key name="hover" qpos="0 0 0.1 1 0 0 0" ctrl="0.27468 0 0 0"/>
  </keyframe>
</mujoco>
