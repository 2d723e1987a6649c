<!-- Differential-drive UGV: chassis, two driven wheels with torque motors, a passive caster.
     Pioneer 3-DX class dimensions and mass. See models/README.md for every parameter's source. -->
<mujoco model="ugv_diff">
  <compiler angle="radian" autolimits="true"/>

  <default>
    <default class="ugv">
      <joint damping="0" armature="0"/>
      <site group="5" size="0.02"/>
      <default class="visual">
        <geom group="2" contype="0" conaffinity="0" mass="0"/>
      </default>
      <default class="collision">
        <geom group="3" contype="1" conaffinity="1"/>
        <!-- Tyre contact: a sphere of the wheel radius touches the floor at one point, so turning does
             not scrub across the tread (a cylinder's two contact points resisted yaw by about 40%). -->
        <default class="wheel">
          <geom type="sphere" size="0.0975" friction="1.0 0.005 0.0001"/>
        </default>
        <!-- Frictionless caster: priority makes its condim win over the floor's. -->
        <default class="caster">
          <geom type="sphere" size="0.04" condim="1" priority="1" friction="0 0 0" mass="0.05"/>
        </default>
      </default>
    </default>
  </default>

  <worldbody>
    <!-- Chassis frame origin: the axle midpoint, at wheel-centre height (z = wheel radius). The scene
         composer gives the attachment frame a free joint (MuJoCo allows free joints on top-level bodies only). -->
    <body name="chassis" pos="0 0 0.0975" childclass="ugv">
      <!-- The box carries the chassis mass (7.95 kg), its centre 10 cm behind the axle: the COM then sits
           between axle and caster (about a third of the weight on the caster), so hard braking does not
           tip the vehicle over its wheels (tipping starts near g d / h, about 5 m/s^2). -->
      <geom name="chassis_box" class="visual" type="box" size="0.2275 0.14 0.06" pos="-0.1 0 0.06" mass="7.95" rgba="0.8 0.2 0.1 1"/>
      <geom name="chassis_top" class="visual" type="box" size="0.2 0.12 0.005" pos="-0.1 0 0.125" rgba="0.1 0.1 0.1 1"/>
      <site name="lookahead" pos="0.25 0 0"/>
      <site name="axle" pos="0 0 0"/>
      <!-- Wheels: 0.5 kg solid discs, radius 0.0975 m, width 0.05 m (I_axis = m r^2 / 2). -->
      <body name="left_wheel" pos="0 0.165 0">
        <inertial pos="0 0 0" mass="0.5" diaginertia="0.00129 0.002377 0.00129"/>
        <joint name="left_wheel" type="hinge" axis="0 1 0"/>
        <geom name="left_tyre" class="wheel" rgba="0.15 0.15 0.15 0"/>
        <geom name="left_tyre_visual" class="visual" type="cylinder" size="0.0975 0.025" euler="1.5707963267948966 0 0" rgba="0.15 0.15 0.15 1"/>
        <geom name="left_hub" class="visual" type="cylinder" size="0.04 0.027" euler="1.5707963267948966 0 0" rgba="0.7 0.7 0.7 1"/>
      </body>
      <body name="right_wheel" pos="0 -0.165 0">
        <inertial pos="0 0 0" mass="0.5" diaginertia="0.00129 0.002377 0.00129"/>
        <joint name="right_wheel" type="hinge" axis="0 1 0"/>
        <geom name="right_tyre" class="wheel" rgba="0.15 0.15 0.15 0"/>
        <geom name="right_tyre_visual" class="visual" type="cylinder" size="0.0975 0.025" euler="1.5707963267948966 0 0" rgba="0.15 0.15 0.15 1"/>
        <geom name="right_hub" class="visual" type="cylinder" size="0.04 0.027" euler="1.5707963267948966 0 0" rgba="0.7 0.7 0.7 1"/>
      </body>
      <body name="caster" pos="-0.28 0 -0.0575">
        <geom name="caster_ball" class="caster" rgba="0.6 0.6 0.6 1"/>
      </body>
    </body>
  </worldbody>

  <actuator>
    <!-- Wheel torques [N m]. 2.5 N m at 0.0975 m radius is 25.6 N per tyre, under the friction limit of the
         load a tyre carries at rest (mu = 1 times about 30 N): the wheels do not spin, and the vehicle
         reaches about 5 m/s^2 with both wheels. -->
    <motor name="left_wheel_torque" joint="left_wheel" gear="1" ctrlrange="-2.5 2.5"/>
    <motor name="right_wheel_torque" joint="right_wheel" gear="1" ctrlrange="-2.5 2.5"/>
  </actuator>

  <sensor>
    <framepos name="position" objtype="site" objname="lookahead"/>
    <framelinvel name="velocity" objtype="site" objname="lookahead"/>
  </sensor>
</mujoco>
