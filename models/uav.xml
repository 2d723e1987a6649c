<!-- Quadrotor-like UAV flying in a horizontal plane at a fixed altitude.
     Mass and inertia: Skydio X2 class (MuJoCo Menagerie skydio_x2/x2.xml mass distribution).
     See models/README.md for every parameter's source. -->
<mujoco model="uav">
  <compiler angle="radian" autolimits="true"/>

  <default>
    <default class="uav">
      <joint damping="0" armature="0" limited="false"/>
      <site group="5" size="0.02"/>
      <default class="visual">
        <geom group="2" contype="0" conaffinity="0" mass="0"/>
      </default>
    </default>
  </default>

  <worldbody>
    <!-- The attachment frame is placed at (0, 0, altitude); slide joints give the world x, y directly. -->
    <body name="body" childclass="uav">
      <inertial pos="0 0 0" mass="1.325" diaginertia="0.0367 0.0254 0.0605"/>
      <joint name="x" type="slide" axis="1 0 0"/>
      <joint name="y" type="slide" axis="0 1 0"/>
      <!-- theta^x: rotation about body y tilts the thrust toward +x (a_x = g tan theta^x). -->
      <joint name="pitch" type="hinge" axis="0 1 0"/>
      <!-- theta^y: rotation about body x tilts the thrust toward -y (a_y = -g tan theta^y / cos theta^x). -->
      <joint name="roll" type="hinge" axis="1 0 0"/>
      <site name="center" pos="0 0 0"/>
      <site name="thrust" pos="0 0 0"/>
      <geom name="frame" class="visual" type="box" size="0.11 0.025 0.02" rgba="0.2 0.2 0.25 1"/>
      <geom name="frame_cross" class="visual" type="box" size="0.025 0.15 0.02" rgba="0.2 0.2 0.25 1"/>
      <geom name="rotor_fl" class="visual" type="cylinder" size="0.13 0.005" pos="0.14 0.18 0.03" rgba="0.3 0.6 0.9 0.5"/>
      <geom name="rotor_fr" class="visual" type="cylinder" size="0.13 0.005" pos="0.14 -0.18 0.03" rgba="0.3 0.6 0.9 0.5"/>
      <geom name="rotor_rl" class="visual" type="cylinder" size="0.13 0.005" pos="-0.14 0.18 0.03" rgba="0.9 0.4 0.3 0.5"/>
      <geom name="rotor_rr" class="visual" type="cylinder" size="0.13 0.005" pos="-0.14 -0.18 0.03" rgba="0.9 0.4 0.3 0.5"/>
    </body>
  </worldbody>

  <actuator>
    <!-- Torque inputs u = (u^x, u^y): torque = k_m L * u, k_m L = 0.1214 N m, |u| <= 15 (ctrlrange is
         replaced by the scenario's input_limit when the scene is composed). -->
    <motor name="pitch_torque" joint="pitch" gear="0.1214" ctrlrange="-15 15"/>
    <motor name="roll_torque" joint="roll" gear="0.1214" ctrlrange="-15 15"/>
    <!-- The collective thrust T along body z [N] (4 rotors x 13 N at most), set every physics step to
         m g / (cos pitch cos roll) so that its vertical part balances gravity. With no z joint only its
         horizontal components do work, T z_x and T z_y: they are applied on the slides directly. (A site
         actuator computes the same two numbers through a dense site Jacobian, one row per dof of the
         whole scene: 40% of mj_step with 128 UAVs.) The ctrlrange is the rotor total, |T z_x| <= T. -->
    <motor name="thrust_x" joint="x" gear="1" ctrlrange="-52 52"/>
    <motor name="thrust_y" joint="y" gear="1" ctrlrange="-52 52"/>
  </actuator>

  <sensor>
    <framepos name="position" objtype="site" objname="center"/>
    <framelinvel name="velocity" objtype="site" objname="center"/>
  </sensor>

  <keyframe>
    <key name="hover" qpos="0 0 0 0" ctrl="0 0 0 0"/>
  </keyframe>
</mujoco>
