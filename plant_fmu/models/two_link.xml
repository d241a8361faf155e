<!--
  Two-link planar manipulator of Moosavian & Papadopoulos, Example 1 (see README.md beside this file).
  Planar arm in the horizontal x-y plane; both hinges turn about z.
  Generalised coordinates q = (q1, q2): q1 = shoulder angle from the x axis, q2 = elbow angle
  relative to link 1 (the textbook convention of the paper's Fig. 1).
-->
<mujoco model="two_link">
  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>
  <!-- The arm moves in a horizontal plane: gravity is switched off (along -z it would do no work on
       z-axis hinges anyway). The integrator and step are overridden by the FMU (RK4, parameter h). -->
  <option gravity="0 0 0" integrator="RK4" timestep="0.001">
    <!-- Nothing here constrains or senses anything: the stages are switched off (same physics, ~20 % faster); switch a stage back on if the model gains what it computes. -->
    <flag contact="disable" constraint="disable" warmstart="disable" sensor="disable" actuation="disable" spring="disable" damper="disable"/>
  </option>

  <default>
    <joint type="hinge" axis="0 0 1" damping="0" armature="0" frictionloss="0" limited="false"/>
    <geom type="capsule" size="0.03" contype="0" conaffinity="0" mass="0"/>
  </default>

  <worldbody>
    <body name="link1" pos="0 0 0">
      <joint name="shoulder"/>
      <!-- m1 = 4 kg, I1 = 0.333 kg m^2 about its centre of mass (z); centre of mass at mid-link. -->
      <inertial pos="0.5 0 0" mass="4.0" diaginertia="0.001 0.333 0.333"/>
      <geom fromto="0 0 0 1 0 0" rgba="0.2 0.4 0.8 1"/>
      <body name="link2" pos="1 0 0">
        <joint name="elbow"/>
        <!-- m2 = 3 kg, I2 = 0.30 kg m^2 about its centre of mass (z); centre of mass at mid-link. -->
        <inertial pos="0.5 0 0" mass="3.0" diaginertia="0.001 0.30 0.30"/>
        <geom fromto="0 0 0 1 0 0" rgba="0.8 0.4 0.2 1"/>
        <site name="end_effector" pos="1 0 0" size="0.02"/>
      </body>
    </body>
  </worldbody>

  <!-- The paper's initial state (q1, q2, dq1, dq2) = (0.03, pi/2, 1.5, -1.0): the FMU's default q0, qd0. -->
  <keyframe>
    <key name="initial" qpos="0.03 1.5707963267948966" qvel="1.5 -1.0"/>
  </keyframe>
</mujoco>
