<!--
  A linear plant: a 1 kg carriage sliding along x carries a 1 kg mass sliding along y, so that
  H = diag(2, 1) kg and H q̈ = τ exactly, with q = (x, y) in metres and τ in newtons. The task point
  is the mass, so J = I. For checking laws and the linear analysis (see README.md beside this file).
-->
<mujoco model="point_mass">
  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>
  <option gravity="0 0 0" integrator="RK4" timestep="0.001">
    <flag contact="disable" constraint="disable" warmstart="disable" sensor="disable" actuation="disable"
          spring="disable" damper="disable"/>
  </option>
  <worldbody>
    <body name="carriage">
      <joint name="x" type="slide" axis="1 0 0"/>
      <inertial pos="0 0 0" mass="1.0" diaginertia="0.01 0.01 0.01"/>
      <body name="mass">
        <joint name="y" type="slide" axis="0 1 0"/>
        <inertial pos="0 0 0" mass="1.0" diaginertia="0.01 0.01 0.01"/>
        <geom type="sphere" size="0.05" contype="0" conaffinity="0" mass="0"/>
        <site name="end_effector" pos="0 0 0" size="0.02"/>
      </body>
    </body>
  </worldbody>
  <keyframe>
    <key name="initial" qpos="0.01 0.0" qvel="0 0"/>
  </keyframe>
</mujoco>
