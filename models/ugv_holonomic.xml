<!-- Holonomic UGV for ablations: the same chassis on planar slide joints, driven by planar forces, so the
     output point is the exact double integrator (30). No wheel contacts. See models/README.md. -->
<mujoco model="ugv_holonomic">
  <compiler angle="radian" autolimits="true"/>

  <default>
    <default class="ugv">
      <joint damping="0" armature="0" limited="false"/>
      <site group="5" size="0.02"/>
      <default class="visual">
        <geom group="2" contype="0" conaffinity="0" mass="0"/>
      </default>
    </default>
  </default>

  <worldbody>
    <!-- Body frame origin: the output point, at wheel-centre height; x, y slides give world x, y. -->
    <body name="chassis" pos="0 0 0.0975" childclass="ugv">
      <inertial pos="0 0 0" mass="9.0" diaginertia="0.12 0.17 0.25"/>
      <joint name="x" type="slide" axis="1 0 0"/>
      <joint name="y" type="slide" axis="0 1 0"/>
      <site name="lookahead" pos="0 0 0"/>
      <geom name="chassis_box" class="visual" type="box" size="0.2275 0.14 0.06" pos="-0.30 0 0.06" rgba="0.8 0.5 0.1 1"/>
      <geom name="left_tyre" class="visual" type="cylinder" size="0.0975 0.025" pos="-0.25 0.165 0" euler="1.5707963267948966 0 0" rgba="0.15 0.15 0.15 1"/>
      <geom name="right_tyre" class="visual" type="cylinder" size="0.0975 0.025" pos="-0.25 -0.165 0" euler="1.5707963267948966 0 0" rgba="0.15 0.15 0.15 1"/>
    </body>
  </worldbody>

  <actuator>
    <!-- ctrl is the point acceleration [m/s^2]; the scene composer sets gear to the body mass [kg] read from
         this file's compiled model, and ctrlrange to the scenario's input_limit. -->
    <motor name="force_x" joint="x" gear="9.0" ctrlrange="-15 15"/>
    <motor name="force_y" joint="y" gear="9.0" ctrlrange="-15 15"/>
  </actuator>

  <sensor>
    <framepos name="position" objtype="site" objname="lookahead"/>
    <framelinvel name="velocity" objtype="site" objname="lookahead"/>
  </sensor>
</mujoco>
