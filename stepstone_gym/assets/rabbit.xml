<!--
  RABBIT, the five-link planar biped (Chevallereau et al., IEEE CSM 2003, Table II).

  Conventions (shared by every module through stepstone_gym.robot):
  * Sagittal plane x (forward) / z (up); every hinge turns about +y, so a positive
    angle tilts an upward-pointing link forward and swings a downward-pointing link
    backward.
  * Planar root: slide rootx, slide rootz, hinge rooty (torso pitch from vertical,
    positive = leaning forward). The torso frame origin is the hip.
  * hip angles are femur-relative-to-torso, knee angles tibia-relative-to-femur
    (positive = flexed, foot behind the knee line).
  * Point feet: sites at the tibia ends. A 1 cm sphere centred on each foot site gives
    MuJoCo a contact geometry; the floor top is lowered by that radius so that the
    foot site is at z = 0 when the sphere touches it (both physics backends agree on
    foot heights).
  * The payload body is welded to the torso. Its mass (0 kg here) and position are
    set at run time (RabbitModel), and it has no inertia about its own centre: a point
    load.
  * Rotor inertia (reflected 50^2 * 3.32e-4 = 0.83 kg m^2 per joint) is left out, as
    in most published HZD models; RabbitModel(rotor_inertia=True) sets it as joint
    armature.
  * Collision bits: links (contype 2) collide with the ground (conaffinity 2) but not
    with each other, so the legs may pass in the plane.
-->
<mujoco model="rabbit">
  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>
  <option timestep="0.0005" gravity="0 0 -9.81" integrator="implicitfast"/>

  <default>
    <joint type="hinge" axis="0 1 0" damping="0" armature="0"/>
    <geom contype="2" conaffinity="0" condim="3" friction="0.8 0.005 0.0001"
          rgba="0.75 0.75 0.8 1"/>
    <motor ctrlrange="-150 150" gear="1"/>
  </default>

  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.25 0.3 0.35" rgb2="0.3 0.35 0.4"
             width="512" height="512"/>
    <material name="grid" texture="grid" texrepeat="8 8" reflectance="0.0"/>
  </asset>

  <worldbody>
    <light name="sun" pos="0 -3 4" dir="0 1 -1" directional="true"/>
    <geom name="floor" type="plane" pos="0 0 -0.01" size="200 2 0.1" material="grid"
          contype="1" conaffinity="2"/>
    <body name="torso" pos="0 0 0">
      <camera name="track" mode="trackcom" pos="0 -3.2 0.1" xyaxes="1 0 0 0 0 1"/>
      <joint name="rootx" type="slide" axis="1 0 0"/>
      <joint name="rootz" type="slide" axis="0 0 1"/>
      <joint name="rooty" type="hinge" axis="0 1 0"/>
      <inertial pos="0 0 0.24" mass="12" diaginertia="1.33 1.33 0.01"/>
      <geom name="torso" type="capsule" fromto="0 0 0.04 0 0 0.625" size="0.04"
            rgba="0.2 0.45 0.8 1"/>
      <site name="hip" pos="0 0 0" size="0.02"/>
      <body name="payload" pos="0 0 0.24">
        <inertial pos="0 0 0" mass="0" diaginertia="0 0 0"/>
        <site name="payload" pos="0 0 0" size="0.05" rgba="0.9 0.5 0.1 0.6"/>
      </body>
      <body name="left_femur" pos="0 0 0">
        <joint name="left_hip"/>
        <inertial pos="0 0 -0.11" mass="6.8" diaginertia="0.47 0.47 0.01"/>
        <geom name="left_femur" type="capsule" fromto="0 0 0 0 0 -0.4" size="0.025"/>
        <body name="left_tibia" pos="0 0 -0.4">
          <joint name="left_knee"/>
          <inertial pos="0 0 -0.24" mass="3.2" diaginertia="0.2 0.2 0.01"/>
          <geom name="left_tibia" type="capsule" fromto="0 0 0 0 0 -0.35" size="0.02"/>
          <geom name="left_foot" type="sphere" pos="0 0 -0.4" size="0.01"
                rgba="0.85 0.2 0.2 1"/>
          <site name="left_foot" pos="0 0 -0.4" size="0.012"/>
        </body>
      </body>
      <body name="right_femur" pos="0 0 0">
        <joint name="right_hip"/>
        <inertial pos="0 0 -0.11" mass="6.8" diaginertia="0.47 0.47 0.01"/>
        <geom name="right_femur" type="capsule" fromto="0 0 0 0 0 -0.4" size="0.025"
              rgba="0.55 0.55 0.6 1"/>
        <body name="right_tibia" pos="0 0 -0.4">
          <joint name="right_knee"/>
          <inertial pos="0 0 -0.24" mass="3.2" diaginertia="0.2 0.2 0.01"/>
          <geom name="right_tibia" type="capsule" fromto="0 0 0 0 0 -0.35" size="0.02"
                rgba="0.55 0.55 0.6 1"/>
          <geom name="right_foot" type="sphere" pos="0 0 -0.4" size="0.01"
                rgba="0.2 0.7 0.3 1"/>
          <site name="right_foot" pos="0 0 -0.4" size="0.012"/>
        </body>
      </body>
    </body>
  </worldbody>

  <keyframe>
    <key name="home" qpos="0 0.8 0 0 0 0 0"/>
  </keyframe>

  <actuator>
    <motor name="left_hip" joint="left_hip"/>
    <motor name="left_knee" joint="left_knee"/>
    <motor name="right_hip" joint="right_hip"/>
    <motor name="right_knee" joint="right_knee"/>
  </actuator>
</mujoco>
