<!-- Quadrotor UAV as a free rigid body lifted by four rotors (plant.uav = "rigid").
     The same airframe as uav.xml (Skydio X2 class mass, inertia and rotor limits), but nothing holds it
     in the altitude plane: gravity acts, and the vehicle stays up by its rotors and the hold loop in
     hmas_mj/sim/rigid_uav.py. See models/README.md for every parameter's source. -->
<mujoco model="uav_rigid">
  <compiler angle="radian" autolimits="true"/>

  <custom>
    <!-- k_m L: the pitch and roll torque per unit of the controller's input [N m] (as uav.xml's gear). -->
    <numeric name="torque_per_input" data="0.1214"/>
    <!-- Linear drag on the body's velocity [N s/m] (plant.drag replaces it). -->
    <numeric name="drag" data="0.15"/>
  </custom>

  <default>
    <default class="uav">
      <site group="5" size="0.02"/>
      <!-- One rotor: thrust [N] along the rotor site's z (the body z), with its reaction torque about z
           (gear[5], 0.0201 N m per N); a first-order lag of dynprm[0] seconds (plant.motor_lag). -->
      <general ctrlrange="0 13" dyntype="filterexact" dynprm="0.02" gaintype="fixed" gainprm="1"
               biastype="none"/>
      <default class="visual">
        <geom group="2" contype="0" conaffinity="0" mass="0"/>
      </default>
    </default>
  </default>

  <worldbody>
    <!-- The scene composer attaches this body under a frame with a free joint at the formation altitude. -->
    <body name="body" childclass="uav">
      <inertial pos="0 0 0" mass="1.325" diaginertia="0.0367 0.0254 0.0605"/>
      <site name="center" pos="0 0 0"/>
      <!-- Rotor sites in the body's horizontal plane through the centre of mass (a thrust along z gives
           the same torque at any height on its line). -->
      <site name="rotor_fl" pos="0.14 0.18 0"/>
      <site name="rotor_fr" pos="0.14 -0.18 0"/>
      <site name="rotor_rl" pos="-0.14 0.18 0"/>
      <site name="rotor_rr" pos="-0.14 -0.18 0"/>
      <geom name="frame" class="visual" type="box" size="0.11 0.025 0.02" rgba="0.2 0.2 0.25 1"/>
      <geom name="frame_cross" class="visual" type="box" size="0.025 0.15 0.02" rgba="0.2 0.2 0.25 1"/>
      <geom name="rotor_fl" class="visual" type="cylinder" size="0.13 0.005" pos="0.14 0.18 0.03" rgba="0.3 0.6 0.9 0.5"/>
      <geom name="rotor_fr" class="visual" type="cylinder" size="0.13 0.005" pos="0.14 -0.18 0.03" rgba="0.3 0.6 0.9 0.5"/>
      <geom name="rotor_rl" class="visual" type="cylinder" size="0.13 0.005" pos="-0.14 0.18 0.03" rgba="0.9 0.4 0.3 0.5"/>
      <geom name="rotor_rr" class="visual" type="cylinder" size="0.13 0.005" pos="-0.14 -0.18 0.03" rgba="0.9 0.4 0.3 0.5"/>
    </body>
  </worldbody>

  <actuator>
    <!-- Diagonal rotors spin the same way, so their reaction torques about z share a sign. -->
    <general name="rotor_fl" class="uav" site="rotor_fl" gear="0 0 1 0 0 0.0201"/>
    <general name="rotor_rr" class="uav" site="rotor_rr" gear="0 0 1 0 0 0.0201"/>
    <general name="rotor_fr" class="uav" site="rotor_fr" gear="0 0 1 0 0 -0.0201"/>
    <general name="rotor_rl" class="uav" site="rotor_rl" gear="0 0 1 0 0 -0.0201"/>
  </actuator>

  <sensor>
    <framepos name="position" objtype="site" objname="center"/>
    <framelinvel name="velocity" objtype="site" objname="center"/>
  </sensor>
</mujoco>
