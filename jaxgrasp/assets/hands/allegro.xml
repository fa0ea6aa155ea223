<!--
  jaxgrasp built-in hand: a right four-finger, 16-DoF hand with the kinematic
  dimensions of the Wonik Allegro Hand v3 (right). Primitive collision geometry only
  (boxes and capsules), no meshes. See README.md next to this file for sources,
  conventions (frames, palm normal, site axes) and licence.

  Frame convention: the palm body sits in the MJCF world frame rotated by
  quat="0 1 0 1" (as in MuJoCo Menagerie's wonik_allegro), so in the MJCF world
  the palm faces +z and the fingers point along +x. The hand's wrist pose in
  jaxgrasp is the pose of this MJCF world frame.
-->
<mujoco model="jaxgrasp_allegro_right">
  <compiler angle="radian" autolimits="true"/>

  <default>
    <default class="hand">
      <!-- Flexion axis of every phalanx joint is the link's local +y; positive
           flexion turns the link's +z (along the finger) towards +x (palm side). -->
      <joint type="hinge" axis="0 1 0" damping="0.1" armature="0.002"/>
      <position kp="2" forcerange="-0.7 0.7"/>
      <!-- Hand geoms touch objects (contype/conaffinity bit 0 of the scene) but not
           each other: contype=2 never meets conaffinity=1 of another hand geom. -->
      <geom type="box" contype="2" conaffinity="1" condim="3" friction="1 0.005 0.0001"
            rgba="0.25 0.25 0.28 1"/>
      <site type="sphere" size="0.003" rgba="1 0.2 0.2 1" group="4"/>

      <!-- Fingertips additionally collide with each other (bit 2), so that the thumb
           cannot pass through an opposing fingertip in a pinch. -->
      <default class="tip">
        <geom type="capsule" size="0.012" contype="6" conaffinity="5" condim="4"
              friction="1 0.005 0.0001" rgba="0.9 0.9 0.9 1"/>
      </default>

      <!-- Joint ranges (radians) are those of the Allegro right hand description. -->
      <default class="abduction">
        <joint axis="0 0 1" range="-0.47 0.47"/>
        <position ctrlrange="-0.47 0.47"/>
      </default>
      <default class="flex_proximal">
        <joint range="-0.196 1.61"/>
        <position ctrlrange="-0.196 1.61"/>
      </default>
      <default class="flex_medial">
        <joint range="-0.174 1.709"/>
        <position ctrlrange="-0.174 1.709"/>
      </default>
      <default class="flex_distal">
        <joint range="-0.227 1.618"/>
        <position ctrlrange="-0.227 1.618"/>
      </default>
      <default class="thumb_rotation">
        <joint axis="-1 0 0" range="0.263 1.396"/>
        <position ctrlrange="0.263 1.396"/>
      </default>
      <default class="thumb_abduction">
        <joint axis="0 0 1" range="-0.105 1.163"/>
        <position ctrlrange="-0.105 1.163"/>
      </default>
      <default class="thumb_flex_medial">
        <joint range="-0.189 1.644"/>
        <position ctrlrange="-0.189 1.644"/>
      </default>
      <default class="thumb_flex_distal">
        <joint range="-0.162 1.719"/>
        <position ctrlrange="-0.162 1.719"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="palm" quat="0 1 0 1" childclass="hand">
      <!-- Palm slab: x is the thickness (palm face at x = +0.0105), y the width,
           z from the wrist (z = -0.095) to the knuckles (z = 0). -->
      <inertial pos="-0.0095 0 -0.0475" mass="0.4" diaginertia="7.3e-4 3.5e-4 4.8e-4"/>
      <geom name="palm" size="0.02 0.0565 0.0475" pos="-0.0095 0 -0.0475"/>
      <!-- Site z axis = palm normal, pointing out of the palm face towards where the
           fingers close (the palm body's +x axis; +z of the MJCF world). -->
      <site name="palm_center" pos="0.0105 0 -0.0475" zaxis="1 0 0"/>

      <!-- Index (first) finger: knuckle at y = +0.0435, splayed 5 deg about x. -->
      <body name="ff_base" pos="0 0.0435 -0.001542" quat="0.999048 -0.0436194 0 0">
        <joint name="ffj0" class="abduction"/>
        <inertial pos="0 0 0.0082" mass="0.012" diaginertia="1.0e-6 6.5e-7 1.1e-6"/>
        <geom name="ff_base" size="0.0098 0.0137 0.0082" pos="0 0 0.0082"/>
        <body name="ff_proximal" pos="0 0 0.0164">
          <joint name="ffj1" class="flex_proximal"/>
          <inertial pos="0 0 0.027" mass="0.045" diaginertia="1.4e-5 1.2e-5 4.3e-6"/>
          <geom name="ff_proximal" size="0.0098 0.0137 0.027" pos="0 0 0.027"/>
          <body name="ff_medial" pos="0 0 0.054">
            <joint name="ffj2" class="flex_medial"/>
            <inertial pos="0 0 0.0192" mass="0.035" diaginertia="6.5e-6 5.4e-6 3.3e-6"/>
            <geom name="ff_medial" size="0.0098 0.0137 0.0192" pos="0 0 0.0192"/>
            <body name="ff_distal" pos="0 0 0.0384">
              <joint name="ffj3" class="flex_distal"/>
              <inertial pos="0 0 0.008" mass="0.01" diaginertia="8.4e-7 5.3e-7 9.5e-7"/>
              <geom name="ff_distal" size="0.0098 0.0137 0.008" pos="0 0 0.008"/>
              <!-- Tip frame: origin at the centre of the fingertip hemisphere. -->
              <body name="ff_tip" pos="0 0 0.0267">
                <inertial pos="0 0 -0.0065" mass="0.015" diaginertia="2.3e-6 2.3e-6 1.1e-6"/>
                <geom name="ff_tip" class="tip" fromto="0 0 -0.013 0 0 0"/>
                <site name="ff_tip" pos="0.012 0 0" zaxis="1 0 0"/>
              </body>
            </body>
          </body>
        </body>
      </body>

      <!-- Middle finger: knuckle on the palm's centre line, no splay. -->
      <body name="mf_base" pos="0 0 0.0007">
        <joint name="mfj0" class="abduction"/>
        <inertial pos="0 0 0.0082" mass="0.012" diaginertia="1.0e-6 6.5e-7 1.1e-6"/>
        <geom name="mf_base" size="0.0098 0.0137 0.0082" pos="0 0 0.0082"/>
        <body name="mf_proximal" pos="0 0 0.0164">
          <joint name="mfj1" class="flex_proximal"/>
          <inertial pos="0 0 0.027" mass="0.045" diaginertia="1.4e-5 1.2e-5 4.3e-6"/>
          <geom name="mf_proximal" size="0.0098 0.0137 0.027" pos="0 0 0.027"/>
          <body name="mf_medial" pos="0 0 0.054">
            <joint name="mfj2" class="flex_medial"/>
            <inertial pos="0 0 0.0192" mass="0.035" diaginertia="6.5e-6 5.4e-6 3.3e-6"/>
            <geom name="mf_medial" size="0.0098 0.0137 0.0192" pos="0 0 0.0192"/>
            <body name="mf_distal" pos="0 0 0.0384">
              <joint name="mfj3" class="flex_distal"/>
              <inertial pos="0 0 0.008" mass="0.01" diaginertia="8.4e-7 5.3e-7 9.5e-7"/>
              <geom name="mf_distal" size="0.0098 0.0137 0.008" pos="0 0 0.008"/>
              <body name="mf_tip" pos="0 0 0.0267">
                <inertial pos="0 0 -0.0065" mass="0.015" diaginertia="2.3e-6 2.3e-6 1.1e-6"/>
                <geom name="mf_tip" class="tip" fromto="0 0 -0.013 0 0 0"/>
                <site name="mf_tip" pos="0.012 0 0" zaxis="1 0 0"/>
              </body>
            </body>
          </body>
        </body>
      </body>

      <!-- Ring finger: knuckle at y = -0.0435, splayed -5 deg about x. -->
      <body name="rf_base" pos="0 -0.0435 -0.001542" quat="0.999048 0.0436194 0 0">
        <joint name="rfj0" class="abduction"/>
        <inertial pos="0 0 0.0082" mass="0.012" diaginertia="1.0e-6 6.5e-7 1.1e-6"/>
        <geom name="rf_base" size="0.0098 0.0137 0.0082" pos="0 0 0.0082"/>
        <body name="rf_proximal" pos="0 0 0.0164">
          <joint name="rfj1" class="flex_proximal"/>
          <inertial pos="0 0 0.027" mass="0.045" diaginertia="1.4e-5 1.2e-5 4.3e-6"/>
          <geom name="rf_proximal" size="0.0098 0.0137 0.027" pos="0 0 0.027"/>
          <body name="rf_medial" pos="0 0 0.054">
            <joint name="rfj2" class="flex_medial"/>
            <inertial pos="0 0 0.0192" mass="0.035" diaginertia="6.5e-6 5.4e-6 3.3e-6"/>
            <geom name="rf_medial" size="0.0098 0.0137 0.0192" pos="0 0 0.0192"/>
            <body name="rf_distal" pos="0 0 0.0384">
              <joint name="rfj3" class="flex_distal"/>
              <inertial pos="0 0 0.008" mass="0.01" diaginertia="8.4e-7 5.3e-7 9.5e-7"/>
              <geom name="rf_distal" size="0.0098 0.0137 0.008" pos="0 0 0.008"/>
              <body name="rf_tip" pos="0 0 0.0267">
                <inertial pos="0 0 -0.0065" mass="0.015" diaginertia="2.3e-6 2.3e-6 1.1e-6"/>
                <geom name="rf_tip" class="tip" fromto="0 0 -0.013 0 0 0"/>
                <site name="rf_tip" pos="0.012 0 0" zaxis="1 0 0"/>
              </body>
            </body>
          </body>
        </body>
      </body>

      <!-- Thumb: base inside the palm near the wrist on the +y (index) side; first
           joint rotates the thumb about -x (opposition), then abduction, then two
           flexion joints about the local +y. -->
      <body name="th_base" pos="-0.0182 0.019333 -0.045987"
            quat="0.477714 -0.521334 -0.521334 -0.477714">
        <joint name="thj0" class="thumb_rotation"/>
        <inertial pos="-0.018 0.009 0.0145" mass="0.018" diaginertia="4.9e-6 5.0e-6 3.7e-6"/>
        <geom name="th_base" size="0.0178 0.017 0.0228" pos="-0.018 0.009 0.0145"/>
        <body name="th_proximal" pos="-0.027 0.005 0.0399">
          <joint name="thj1" class="thumb_abduction"/>
          <inertial pos="0 0 0.00885" mass="0.012" diaginertia="1.1e-6 7.0e-7 1.1e-6"/>
          <geom name="th_proximal" size="0.0098 0.0137 0.00885" pos="0 0 0.00885"/>
          <body name="th_medial" pos="0 0 0.0177">
            <joint name="thj2" class="thumb_flex_medial"/>
            <inertial pos="0 0 0.0257" mass="0.038" diaginertia="1.1e-5 9.6e-6 3.6e-6"/>
            <geom name="th_medial" size="0.0098 0.0137 0.0257" pos="0 0 0.0257"/>
            <body name="th_distal" pos="0 0 0.0514">
              <joint name="thj3" class="thumb_flex_distal"/>
              <inertial pos="0 0 0.012" mass="0.025" diaginertia="2.8e-6 2.0e-6 2.4e-6"/>
              <geom name="th_distal" size="0.0098 0.0137 0.012" pos="0 0 0.012"/>
              <body name="th_tip" pos="0 0 0.0423">
                <inertial pos="0 0 -0.01" mass="0.015" diaginertia="3.0e-6 3.0e-6 1.1e-6"/>
                <geom name="th_tip" class="tip" fromto="0 0 -0.02 0 0 0"/>
                <site name="th_tip" pos="0.012 0 0" zaxis="1 0 0"/>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <!-- One position servo per joint, in joint order. -->
  <actuator>
    <position name="ffa0" joint="ffj0" class="abduction"/>
    <position name="ffa1" joint="ffj1" class="flex_proximal"/>
    <position name="ffa2" joint="ffj2" class="flex_medial"/>
    <position name="ffa3" joint="ffj3" class="flex_distal"/>
    <position name="mfa0" joint="mfj0" class="abduction"/>
    <position name="mfa1" joint="mfj1" class="flex_proximal"/>
    <position name="mfa2" joint="mfj2" class="flex_medial"/>
    <position name="mfa3" joint="mfj3" class="flex_distal"/>
    <position name="rfa0" joint="rfj0" class="abduction"/>
    <position name="rfa1" joint="rfj1" class="flex_proximal"/>
    <position name="rfa2" joint="rfj2" class="flex_medial"/>
    <position name="rfa3" joint="rfj3" class="flex_distal"/>
    <position name="tha0" joint="thj0" class="thumb_rotation"/>
    <position name="tha1" joint="thj1" class="thumb_abduction"/>
    <position name="tha2" joint="thj2" class="thumb_flex_medial"/>
    <position name="tha3" joint="thj3" class="thumb_flex_distal"/>
  </actuator>
</mujoco>
