<!--
  A space free-flyer with two 4-joint arms: the paper's Example 2 system (14 DOF), built from SPART's
  published example spacecraft (see README.md beside this file for the source of every number).

  Generalised coordinates (MuJoCo's conventions for a free joint, nq = 15, nv = 14):
    q[1..3]   base position in the world, m          qd[1..3]   base linear velocity, world frame, m/s
    q[4..7]   base orientation quaternion (w, x, y, z) qd[4..6]   base angular velocity, BODY frame, rad/s
    q[8..11]  arm 1 joints q1..q4, rad                qd[7..10]  arm 1 joint rates, rad/s
    q[12..15] arm 2 joints q1..q4, rad                qd[11..14] arm 2 joint rates, rad/s
  The FMU's inputs tau[1..14] are the matching generalised forces (MuJoCo qfrc_applied): tau[1..3] a
  force on the base at its centre of mass in the WORLD frame, tau[4..6] a torque on the base in its
  BODY frame, tau[7..14] the joint torques.

  Base frame: x forward (the face the arms are mounted on), z up, y to arm 1's side. Each arm: joint 1
  turns about the base z axis (yaw), joints 2-4 about the yawed y axis (pitch; a positive angle turns
  the next link from +x towards -z); at q = 0 an arm sticks straight out along +x.
-->
<mujoco model="free_flyer">
  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>
  <!-- In orbit: no gravity. Nothing constrains or senses anything, so those stages are off; the FMU
       forces RK4 with its own step (parameter h) whatever this says. -->
  <option gravity="0 0 0" integrator="RK4" timestep="0.001">
    <flag contact="disable" constraint="disable" warmstart="disable" sensor="disable" actuation="disable"
          spring="disable" damper="disable"/>
  </option>

  <default>
    <!-- No armature, damping, friction, springs or limits: any of them would exchange momentum with
         nothing, and the free-floating system must conserve its linear and angular momentum. -->
    <joint type="hinge" damping="0" armature="0" frictionloss="0" stiffness="0" limited="false"/>
    <geom contype="0" conaffinity="0" mass="0"/>
  </default>

  <worldbody>
    <body name="base" pos="0 0 0">
      <freejoint name="base"/>
      <!-- SPART SC_3DoF "Spacecraft": 100 kg, 0.75 m cube, 9.3 kg m^2 about every axis, CoM at its centre. -->
      <inertial pos="0 0 0" mass="100" diaginertia="9.3 9.3 9.3"/>
      <geom type="box" size="0.375 0.375 0.375" rgba="0.6 0.6 0.6 1"/>
      <site name="base" pos="0 0 0" size="0.02"/>

      <!-- Arm 1 on the front face (x = +0.375 m), y = +0.25 m. -->
      <body name="arm1_mount" pos="0.375 0.25 0">
        <!-- SPART SC_3DoF Link_0 (a fixed post): 5 kg, 0.25 m, 0.05 kg m^2, CoM at mid-length. -->
        <inertial pos="0.125 0 0" mass="5" diaginertia="0.05 0.05 0.05"/>
        <geom type="capsule" fromto="0 0 0 0.25 0 0" size="0.05"/>
        <body name="arm1_link1" pos="0.25 0 0">
          <joint name="arm1_q1" axis="0 0 1"/>
          <!-- SPART Link_1: 5 kg, 0.2 m, 0.05 kg m^2. -->
          <inertial pos="0.1 0 0" mass="5" diaginertia="0.05 0.05 0.05"/>
          <geom type="capsule" fromto="0 0 0 0.2 0 0" size="0.05" rgba="0.5 0.7 1 1"/>
          <site name="arm1_shoulder" pos="0.2 0 0" size="0.02"/>
          <body name="arm1_link2" pos="0.2 0 0">
            <joint name="arm1_q2" axis="0 1 0"/>
            <!-- SPART Link_2: 10 kg, 0.75 m, 0.1 kg m^2. -->
            <inertial pos="0.375 0 0" mass="10" diaginertia="0.1 0.1 0.1"/>
            <geom type="capsule" fromto="0 0 0 0.75 0 0" size="0.05" rgba="0.5 0.7 1 1"/>
            <body name="arm1_link3" pos="0.75 0 0">
              <joint name="arm1_q3" axis="0 1 0"/>
              <!-- SPART Link_3: 10 kg, 0.75 m, 0.1 kg m^2. -->
              <inertial pos="0.375 0 0" mass="10" diaginertia="0.1 0.1 0.1"/>
              <geom type="capsule" fromto="0 0 0 0.75 0 0" size="0.05" rgba="0.5 0.7 1 1"/>
              <body name="arm1_link4" pos="0.75 0 0">
                <joint name="arm1_q4" axis="0 1 0"/>
                <!-- Wrist and end effector (assumed, not in SPART's 3-joint arm): 5 kg, 0.5 m, 0.05 kg m^2. -->
                <inertial pos="0.25 0 0" mass="5" diaginertia="0.05 0.05 0.05"/>
                <geom type="capsule" fromto="0 0 0 0.5 0 0" size="0.04" rgba="1 0.42 0.04 1"/>
                <site name="ee1" pos="0.5 0 0" size="0.03"/>
              </body>
            </body>
          </body>
        </body>
      </body>

      <!-- Arm 2: arm 1 mirrored in the x-z plane (y = -0.25 m). -->
      <body name="arm2_mount" pos="0.375 -0.25 0">
        <inertial pos="0.125 0 0" mass="5" diaginertia="0.05 0.05 0.05"/>
        <geom type="capsule" fromto="0 0 0 0.25 0 0" size="0.05"/>
        <body name="arm2_link1" pos="0.25 0 0">
          <joint name="arm2_q1" axis="0 0 1"/>
          <inertial pos="0.1 0 0" mass="5" diaginertia="0.05 0.05 0.05"/>
          <geom type="capsule" fromto="0 0 0 0.2 0 0" size="0.05" rgba="0.5 0.7 1 1"/>
          <site name="arm2_shoulder" pos="0.2 0 0" size="0.02"/>
          <body name="arm2_link2" pos="0.2 0 0">
            <joint name="arm2_q2" axis="0 1 0"/>
            <inertial pos="0.375 0 0" mass="10" diaginertia="0.1 0.1 0.1"/>
            <geom type="capsule" fromto="0 0 0 0.75 0 0" size="0.05" rgba="0.5 0.7 1 1"/>
            <body name="arm2_link3" pos="0.75 0 0">
              <joint name="arm2_q3" axis="0 1 0"/>
              <inertial pos="0.375 0 0" mass="10" diaginertia="0.1 0.1 0.1"/>
              <geom type="capsule" fromto="0 0 0 0.75 0 0" size="0.05" rgba="0.5 0.7 1 1"/>
              <body name="arm2_link4" pos="0.75 0 0">
                <joint name="arm2_q4" axis="0 1 0"/>
                <inertial pos="0.25 0 0" mass="5" diaginertia="0.05 0.05 0.05"/>
                <geom type="capsule" fromto="0 0 0 0.5 0 0" size="0.04" rgba="1 0.42 0.04 1"/>
                <site name="ee2" pos="0.5 0 0" size="0.03"/>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <!-- The start of Example 2: the base at the origin, level, at rest; each arm in its hold configuration
       (yaw 10 degrees outwards, pitches -70, 130, -60 degrees: the end effector level, 1.33 m out from the
       shoulder). -->
  <keyframe>
    <key name="hold"
         qpos="0 0 0  1 0 0 0
               0.17453292519943295 -1.2217304763960306 2.2689280275926285 -1.0471975511965976
               -0.17453292519943295 -1.2217304763960306 2.2689280275926285 -1.0471975511965976"
         qvel="0 0 0 0 0 0 0 0 0 0 0 0 0 0"/>
  </keyframe>
</mujoco>
