<!-- Arena: floor, sky, lights and named cameras. Agents and obstacles are attached by hmas_mj.scene. -->
<mujoco model="arena">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" gravity="0 0 -9.81" integrator="Euler"/>
  <visual>
    <global offwidth="1920" offheight="1080" azimuth="-60" elevation="-25"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.6 0.6 0.6" specular="0 0 0"/>
    <map znear="0.05" zfar="500"/>
    <quality shadowsize="4096"/>
  </visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.32 0.36 0.34" rgb2="0.26 0.30 0.28" width="512" height="512" mark="edge" markrgb="0.45 0.5 0.47"/>
    <material name="grid" texture="grid" texrepeat="40 40" reflectance="0"/>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.55 0.7 0.9" rgb2="0.9 0.95 1.0" width="256" height="256"/>
  </asset>
  <worldbody>
    <geom name="floor" type="plane" size="80 80 0.1" material="grid" friction="1.0 0.005 0.0001"/>
    <light name="sun" pos="0 0 60" dir="0 0 -1" directional="true" diffuse="0.7 0.7 0.7" castshadow="true"/>
    <light name="fill" pos="20 -20 40" dir="-0.4 0.4 -0.8" directional="true" diffuse="0.25 0.25 0.25" castshadow="false"/>
    <!-- Both frame the paper's workspace: the leader's 10 m circle plus the 3.5 m formation, UAVs at 20 m. -->
    <camera name="overview" pos="-19.7 -26.2 32.1" xyaxes="0.8 -0.6 0 0.37 0.5 0.78" fovy="45"/>
    <camera name="top_down" pos="0 0 52" xyaxes="1 0 0 0 1 0" fovy="45"/>
  </worldbody>
</mujoco>
