<!--
  One MEDUSA in open water: the environment that medusa_sim.vehicle.scene reuses for N vehicles.
  MuJoCo's world is ENU (x East, y North, z up); the water surface is z = 0.
  medusa_sim.vehicle.scene drops the <include> below and attaches each vehicle with its planar joints.
-->
<mujoco model="medusa_scene">
  <include file="medusa.xml"/>

  <!-- Physics step 0.01 s (100 Hz, ten steps per 10 Hz control period), RK4. Auto-reset off:
       medusa_sim.vehicle.plant stops a diverging run with the vehicle's name instead. -->
  <option timestep="0.01" integrator="RK4">
    <flag autoreset="disable"/>
  </option>

  <statistic center="0 0 0" extent="30"/>

  <visual>
    <global offwidth="1280" offheight="720" azimuth="90" elevation="-90"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.5 0.5 0.5" specular="0.1 0.1 0.1"/>
    <rgba haze="0.05 0.18 0.28 1"/>
    <quality shadowsize="2048"/>
  </visual>

  <asset>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.35 0.55 0.75" rgb2="0.02 0.1 0.2"
             width="256" height="256"/>
    <texture name="seabed_tex" type="2d" builtin="checker" rgb1="0.12 0.22 0.30"
             rgb2="0.10 0.19 0.26" width="512" height="512"/>
    <material name="seabed_mat" texture="seabed_tex" texrepeat="40 40"/>
    <material name="water_mat" rgba="0.10 0.45 0.70 0.35" specular="0.6" shininess="0.8"/>
  </asset>

  <worldbody>
    <light name="sun" pos="0 0 80" dir="0 0 -1" directional="true" diffuse="0.7 0.7 0.7"/>
    <geom name="water_surface" type="plane" size="500 500 0.1" pos="0 0 0" material="water_mat"
          contype="0" conaffinity="0" group="1"/>
    <geom name="seabed" type="plane" size="500 500 0.1" pos="0 0 -30" material="seabed_mat"
          contype="0" conaffinity="0" group="0"/>
    <!-- Top-down, North up and East to the right (SPEC 2). -->
    <camera name="top_down" pos="0 0 60" quat="1 0 0 0" fovy="60"/>
  </worldbody>
</mujoco>
