<!--
  MEDUSA-class marine vehicle (IST DSOR), the vehicle alone.

  Frames: MuJoCo's world is ENU with z up; this body frame is x forward, y to port, z up.
  medusa_sim.vehicle.frames is the one module that converts to and from NED (x forward, y starboard,
  z down in the body). The planar joints (x, y, psi) are added at scene assembly
  (medusa_sim.vehicle.scene), as are the hydrodynamic added mass (joint armature), the thruster lag
  (actuator dynamics) and the thrust limits, all from medusa_sim.vehicle.params: this file holds only
  what the geometry decides (mass, inertia, thruster positions). See README.md for the table.
-->
<mujoco model="medusa">
  <compiler angle="radian" inertiafromgeom="true"/>

  <default>
    <default class="medusa">
      <!-- Vehicles do not collide with each other or the water surface. -->
      <geom contype="0" conaffinity="0" group="2"/>
      <site group="3" size="0.02"/>
      <default class="tube">
        <!-- Acrylic housing, 0.15 m diameter x 1.035 m long, axis along body x. -->
        <geom type="cylinder" size="0.075 0.5175" quat="0.70710678 0 0.70710678 0"/>
      </default>
      <default class="frame">
        <!-- Aluminium frame: drawn, its mass lumped into the tubes (see README). -->
        <geom type="box" mass="0" rgba="0.62 0.64 0.66 1"/>
      </default>
      <default class="thruster">
        <geom type="cylinder" size="0.045 0.06" quat="0.70710678 0 0.70710678 0" mass="0"
              rgba="0.1 0.1 0.1 1"/>
      </default>
    </default>
  </default>

  <asset>
    <material name="upper_tube_mat" rgba="0.98 0.72 0.05 1" specular="0.4" shininess="0.5"/>
    <material name="lower_tube_mat" rgba="0.90 0.25 0.10 1" specular="0.4" shininess="0.5"/>
  </asset>

  <worldbody>
    <body name="hull" childclass="medusa">
      <!-- Two 8.5 kg tubes one above the other with a 0.15 m gap: total mass 17 kg (SPEC 3). -->
      <geom name="upper_tube" class="tube" pos="0 0 0.15" mass="8.5" material="upper_tube_mat"/>
      <geom name="lower_tube" class="tube" pos="0 0 -0.15" mass="8.5" material="lower_tube_mat"/>
      <geom name="upper_cap_bow" type="sphere" size="0.075" pos="0.5175 0 0.15" mass="0"
            material="upper_tube_mat"/>
      <geom name="lower_cap_bow" type="sphere" size="0.075" pos="0.5175 0 -0.15" mass="0"
            material="lower_tube_mat"/>
      <geom name="frame_fore" class="frame" size="0.03 0.02 0.15" pos="0.3 0 0"/>
      <geom name="frame_aft" class="frame" size="0.03 0.02 0.15" pos="-0.25 0 0"/>
      <geom name="frame_arm" class="frame" size="0.02 0.15 0.015" pos="-0.25 0 0"/>
      <!-- Stern thrusters, 0.25 m aft of the centre of mass, arm l = 0.15 m (SPEC 3). -->
      <geom name="thruster_port_duct" class="thruster" pos="-0.25 0.15 0"/>
      <geom name="thruster_stbd_duct" class="thruster" pos="-0.25 -0.15 0"/>
      <site name="thruster_port" pos="-0.25 0.15 0"/>
      <site name="thruster_stbd" pos="-0.25 -0.15 0"/>
      <site name="imu" pos="0 0 0"/>
      <site name="gps_antenna" pos="0 0 0.3"/>
    </body>
  </worldbody>

  <actuator>
    <!-- Forward thrust along body x at each thruster; force in newtons. -->
    <general name="thruster_port" site="thruster_port" gear="1 0 0 0 0 0"/>
    <general name="thruster_stbd" site="thruster_stbd" gear="1 0 0 0 0 0"/>
  </actuator>

  <sensor>
    <actuatorfrc name="thrust_port" actuator="thruster_port"/>
    <actuatorfrc name="thrust_stbd" actuator="thruster_stbd"/>
    <velocimeter name="dvl_velocity" site="imu"/>
    <gyro name="imu_gyro" site="imu"/>
    <framepos name="gps_position" objtype="site" objname="gps_antenna"/>
  </sensor>
</mujoco>
