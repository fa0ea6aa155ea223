<!--
  jaxgrasp built-in hand: a generic parallel-jaw gripper (primitive geometry only).
  See README.md next to this file for dimensions, conventions and licence.

  Frame convention: the palm body coincides with the MJCF world frame (identity).
  The approach direction is +z (fingers stick out of the palm's +z face), the
  fingers open along +y (left) and -y (right). The gripper's wrist pose in jaxgrasp
  is the pose of this MJCF world frame.
-->
<mujoco model="jaxgrasp_parallel_jaw">
  <compiler angle="radian" autolimits="true"/>

  <default>
    <default class="gripper">
      <!-- Opening per finger: 0 (pads touch at y = 0) .. 0.04 m (0.08 m stroke). -->
      <joint type="slide" range="0 0.04" damping="5" armature="0.01"/>
      <position kp="500" ctrlrange="0 0.04" forcerange="-20 20"/>
      <!-- Gripper geoms touch objects (bit 0 of the scene) but never each other. -->
      <geom type="box" contype="2" conaffinity="1" condim="3" rgba="0.3 0.3 0.33 1"/>
      <site type="sphere" size="0.003" rgba="1 0.2 0.2 1" group="4"/>
      <default class="pad">
        <geom condim="4" friction="1.2 0.005 0.0001" rgba="0.85 0.85 0.85 1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="palm" childclass="gripper">
      <!-- Palm block, z from 0 to 0.04; its +z face carries the fingers. -->
      <inertial pos="0 0 0.02" mass="0.3" diaginertia="4.0e-4 8.0e-5 4.0e-4"/>
      <geom name="palm" size="0.02 0.06 0.02" pos="0 0 0.02"/>
      <!-- Site z axis = approach direction (+z), on the palm face between the fingers. -->
      <site name="palm_center" pos="0 0 0.04"/>

      <body name="left_finger" pos="0 0 0.04">
        <joint name="left_slide" axis="0 1 0"/>
        <inertial pos="0 0.008 0.025" mass="0.03" diaginertia="6.7e-6 7.3e-6 1.5e-6"/>
        <geom name="left_finger" size="0.01 0.006 0.025" pos="0 0.008 0.025"/>
        <geom name="left_pad" class="pad" size="0.009 0.001 0.02" pos="0 0.001 0.03"/>
        <!-- Pad centre on the contact face; site z axis = outward pad normal (-y). -->
        <site name="left_pad" pos="0 0 0.03" zaxis="0 -1 0"/>
      </body>

      <body name="right_finger" pos="0 0 0.04">
        <joint name="right_slide" axis="0 -1 0"/>
        <inertial pos="0 -0.008 0.025" mass="0.03" diaginertia="6.7e-6 7.3e-6 1.5e-6"/>
        <geom name="right_finger" size="0.01 0.006 0.025" pos="0 -0.008 0.025"/>
        <geom name="right_pad" class="pad" size="0.009 0.001 0.02" pos="0 -0.001 0.03"/>
        <site name="right_pad" pos="0 0 0.03" zaxis="0 1 0"/>
      </body>
    </body>
  </worldbody>

  <!-- The jaws move symmetrically: right_slide = left_slide. -->
  <equality>
    <joint name="jaw_coupling" joint1="right_slide" joint2="left_slide"
           polycoef="0 1 0 0 0"/>
  </equality>

  <!-- One position servo per slide (same target for both keeps the coupling
       satisfied; the equality constraint keeps them together under load). -->
  <actuator>
    <position name="left_act" joint="left_slide" class="gripper"/>
    <position name="right_act" joint="right_slide" class="gripper"/>
  </actuator>
</mujoco>
