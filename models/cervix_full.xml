<!--
  The full cervix: four quarter arms of Smith 2013 (Theor Biol Med Model 10:58) around the
  canal, with a Foley balloon pulled by the catheter. The paper models one quarter and
  proposes four quarters "wrapped in a compliant covering" for a 3-D phantom; the balloon,
  which pushes the arms only through contact, is this project's addition.
  See models/README.md for each value's source and every deviation.

  Frame: z up along the canal axis (gravity -z), the inner os at z = 0, the outer end of the
  canal at z = -cervix_length. Arm k lies in the vertical plane at azimuth 90k degrees; in
  its own frame x points away from the axis, exactly as in cervix_quarter.xml. SI units.
  This file is the default variant (30 mL sphere, 0.5 kg traction, frictionless);
  cervixmj/model.py rebuilds any other parameter set from it with mujoco.MjSpec.
-->
<mujoco model="cervix_full">
  <compiler angle="degree" autolimits="true"/>

  <!-- As in cervix_quarter.xml: implicit springs, dampers and constraint rows. -->
  <option timestep="10" integrator="discrete" gravity="0 0 -9.81" solver="Newton"
          iterations="50" tolerance="1e-12" cone="elliptic">
    <!--
      refsafe off, contact solref 0.001 s: each contact removes its overlap within one step
      (the rigid limit, stable under discrete), so a balloon resting on the walls ends every
      step slightly inside them and its contacts persist into the next step. With refsafe
      on, the softened rows let the walls retreat from under the balloon, the contact is
      lost, and the next 10 s step carries the balloon straight through. Elliptic cones
      keep frictional contacts just as persistent (pyramidal ones separated at once).
    -->
    <flag refsafe="disable"/>
  </option>

  <visual>
    <global offwidth="1280" offheight="720" azimuth="120" elevation="-20"/>
  </visual>

  <default>
    <!-- Inertia regularisation, as in cervix_quarter.xml (tau = 0.05 s against B1). -->
    <joint armature="0.5"/>
    <equality solref="0.02 1" solimp="0.9999 0.9999 0.001"/>
    <default class="pin">
      <!-- Table 1: B1 = 10 N m s/rad; K1 is written by the controller. -->
      <joint type="hinge" axis="0 -1 0" damping="10" stiffness="0"/>
    </default>
    <default class="os">
      <joint type="hinge" axis="0 -1 0"/>
    </default>
    <default class="lateral">
      <!-- Table 1: B2 = 10 N s/m; K2 is written by the controller; springref = s_init. -->
      <joint type="slide" axis="1 0 0" damping="10" stiffness="0" springref="0" armature="987.6543"/>
    </default>
    <default class="axial">
      <joint type="slide" axis="0 0 -1" armature="987.6543"/>
    </default>
    <default class="visual">
      <geom contype="0" conaffinity="0" group="1"/>
    </default>
    <default class="wall">
      <!--
        The canal surface of one arm: a plate along the link, from the anchor to the inner
        os, 1 mm thick on each side (arm_radius_cm) and 1.1 l wide on each side, so that
        the four plates overlap at the corners and form a closed (square) funnel: with
        four bare links a balloon slips sideways between them. Plates collide with the
        balloon only (bit 2), never with each other. friction 0: balloon_friction alone
        sets the pair's coefficient (MuJoCo takes the larger of the two geoms').
      -->
      <geom type="box" contype="2" conaffinity="0" condim="1" friction="0 0 0"
            solref="0.001 1" solimp="0.9999 0.9999 0.001" material="wall" group="2"/>
    </default>
    <default class="uterus">
      <!--
        The lower uterine segment around the balloon: four static plates rising at 60
        degrees from the anchor ring, 8 cm long. Without them an off-axis pull slides the
        balloon sideways off the closed os (the arms are flat at the start). 60 degrees
        leaves room for any balloon up to 1.73 l in radius (200 mL: 3.63 cm < 3.9 cm).
      -->
      <geom type="box" size="0.04 0.08 0.001" contype="2" conaffinity="0" condim="1"
            friction="0 0 0" solref="0.001 1" solimp="0.9999 0.9999 0.001"
            material="uterus" group="2"/>
    </default>
    <default class="balloon">
      <!--
        Nearly hard contact (solimp 0.9999 here and on the walls: MuJoCo mixes the two
        geoms' values), as for the loop closure: MuJoCo caps a row's
        impedance, so a static contact sinks about 1e-4 F h^2 / (effective mass); the
        balloon's armature (987.65 kg, weightless) keeps that under 0.05 cm at a 10 s step.
        condim 1: frictionless by default (balloon_friction sets condim 3 and mu).
      -->
      <geom contype="0" conaffinity="2" condim="1" solref="0.001 1"
            solimp="0.9999 0.9999 0.001" material="balloon" group="0"/>
    </default>
  </default>

  <asset>
    <material name="tissue" rgba="0.85 0.45 0.45 1"/>
    <material name="anchor" rgba="0.35 0.35 0.4 1"/>
    <material name="wall" rgba="0.85 0.45 0.45 0.25"/>
    <material name="uterus" rgba="0.75 0.55 0.55 0.15"/>
    <material name="balloon" rgba="0.95 0.85 0.3 0.8"/>
  </asset>

  <worldbody>
    <light name="top" pos="0 0 0.3" dir="0 0 -1"/>
    <!-- Canal axis, the line the catheter pulls along, from the inner to the outer os. -->
    <geom name="canal_axis" class="visual" type="cylinder" fromto="0 0 0 0 0 -0.0225"
          size="0.0005" rgba="0.2 0.2 0.2 0.4"/>
    <!-- The outer end of the canal (cervix_length_cm = 2.25, as the paper assumes). -->
    <site name="external_os" pos="0 0 -0.0225" type="cylinder" size="0.026 0.0002"
          rgba="0.3 0.3 0.3 0.25"/>
    <!-- The catheter's line of pull leaves the canal here: the traction's reference frame. -->
    <site name="catheter" pos="0 0 -0.0225" size="0.001"/>

    <!-- Arm 0: the quarter mechanism of cervix_quarter.xml, turned 0 degrees about the axis. -->
    <frame name="quarter_0" euler="0 0 0">
      <!-- Lower uterine segment above arm 0 (static): see class "uterus". -->
      <geom name="uterus_0" class="uterus" pos="0.043366 0 0.034141" euler="0 -60 0"/>
      <body name="arm_0" pos="0.0225 0 0">
        <geom name="anchor_0" class="visual" type="sphere" size="0.002" material="anchor"/>
        <joint name="R1_0" class="pin"/>
        <inertial pos="-0.01125 0 0" mass="0.00675" diaginertia="2.84766e-10 2.84766e-7 2.84766e-7"/>
        <geom name="link_0" class="visual" type="capsule" fromto="0 0 0 -0.0225 0 0" size="0.002"
              material="tissue"/>
        <geom name="wall_0" class="wall" pos="-0.01125 0 0" size="0.01125 0.02475 0.001"/>
        <site name="arm_tip_0" pos="-0.0225 0 0" size="0.001"/>
      </body>
      <body name="lateral_0" gravcomp="1">
        <joint name="P1_0" class="lateral"/>
        <inertial pos="0 0 0" mass="1e-6" diaginertia="1e-12 1e-12 1e-12"/>
        <body name="axial_0" gravcomp="1">
          <joint name="P2_0" class="axial"/>
          <inertial pos="0 0 0" mass="1e-6" diaginertia="1e-12 1e-12 1e-12"/>
          <body name="os_0" gravcomp="1">
            <joint name="R2_0" class="os"/>
            <inertial pos="0 0 0" mass="1e-6" diaginertia="1e-12 1e-12 1e-12"/>
            <site name="os_0" pos="0 0 0" size="0.001"/>
          </body>
        </body>
      </body>
    </frame>
    <!-- Arm 1: the quarter mechanism of cervix_quarter.xml, turned 90 degrees about the axis. -->
    <frame name="quarter_1" euler="0 0 90">
      <!-- Lower uterine segment above arm 1 (static): see class "uterus". -->
      <geom name="uterus_1" class="uterus" pos="0.043366 0 0.034141" euler="0 -60 0"/>
      <body name="arm_1" pos="0.0225 0 0">
        <geom name="anchor_1" class="visual" type="sphere" size="0.002" material="anchor"/>
        <joint name="R1_1" class="pin"/>
        <inertial pos="-0.01125 0 0" mass="0.00675" diaginertia="2.84766e-10 2.84766e-7 2.84766e-7"/>
        <geom name="link_1" class="visual" type="capsule" fromto="0 0 0 -0.0225 0 0" size="0.002"
              material="tissue"/>
        <geom name="wall_1" class="wall" pos="-0.01125 0 0" size="0.01125 0.02475 0.001"/>
        <site name="arm_tip_1" pos="-0.0225 0 0" size="0.001"/>
      </body>
      <body name="lateral_1" gravcomp="1">
        <joint name="P1_1" class="lateral"/>
        <inertial pos="0 0 0" mass="1e-6" diaginertia="1e-12 1e-12 1e-12"/>
        <body name="axial_1" gravcomp="1">
          <joint name="P2_1" class="axial"/>
          <inertial pos="0 0 0" mass="1e-6" diaginertia="1e-12 1e-12 1e-12"/>
          <body name="os_1" gravcomp="1">
            <joint name="R2_1" class="os"/>
            <inertial pos="0 0 0" mass="1e-6" diaginertia="1e-12 1e-12 1e-12"/>
            <site name="os_1" pos="0 0 0" size="0.001"/>
          </body>
        </body>
      </body>
    </frame>
    <!-- Arm 2: the quarter mechanism of cervix_quarter.xml, turned 180 degrees about the axis. -->
    <frame name="quarter_2" euler="0 0 180">
      <!-- Lower uterine segment above arm 2 (static): see class "uterus". -->
      <geom name="uterus_2" class="uterus" pos="0.043366 0 0.034141" euler="0 -60 0"/>
      <body name="arm_2" pos="0.0225 0 0">
        <geom name="anchor_2" class="visual" type="sphere" size="0.002" material="anchor"/>
        <joint name="R1_2" class="pin"/>
        <inertial pos="-0.01125 0 0" mass="0.00675" diaginertia="2.84766e-10 2.84766e-7 2.84766e-7"/>
        <geom name="link_2" class="visual" type="capsule" fromto="0 0 0 -0.0225 0 0" size="0.002"
              material="tissue"/>
        <geom name="wall_2" class="wall" pos="-0.01125 0 0" size="0.01125 0.02475 0.001"/>
        <site name="arm_tip_2" pos="-0.0225 0 0" size="0.001"/>
      </body>
      <body name="lateral_2" gravcomp="1">
        <joint name="P1_2" class="lateral"/>
        <inertial pos="0 0 0" mass="1e-6" diaginertia="1e-12 1e-12 1e-12"/>
        <body name="axial_2" gravcomp="1">
          <joint name="P2_2" class="axial"/>
          <inertial pos="0 0 0" mass="1e-6" diaginertia="1e-12 1e-12 1e-12"/>
          <body name="os_2" gravcomp="1">
            <joint name="R2_2" class="os"/>
            <inertial pos="0 0 0" mass="1e-6" diaginertia="1e-12 1e-12 1e-12"/>
            <site name="os_2" pos="0 0 0" size="0.001"/>
          </body>
        </body>
      </body>
    </frame>
    <!-- Arm 3: the quarter mechanism of cervix_quarter.xml, turned 270 degrees about the axis. -->
    <frame name="quarter_3" euler="0 0 270">
      <!-- Lower uterine segment above arm 3 (static): see class "uterus". -->
      <geom name="uterus_3" class="uterus" pos="0.043366 0 0.034141" euler="0 -60 0"/>
      <body name="arm_3" pos="0.0225 0 0">
        <geom name="anchor_3" class="visual" type="sphere" size="0.002" material="anchor"/>
        <joint name="R1_3" class="pin"/>
        <inertial pos="-0.01125 0 0" mass="0.00675" diaginertia="2.84766e-10 2.84766e-7 2.84766e-7"/>
        <geom name="link_3" class="visual" type="capsule" fromto="0 0 0 -0.0225 0 0" size="0.002"
              material="tissue"/>
        <geom name="wall_3" class="wall" pos="-0.01125 0 0" size="0.01125 0.02475 0.001"/>
        <site name="arm_tip_3" pos="-0.0225 0 0" size="0.001"/>
      </body>
      <body name="lateral_3" gravcomp="1">
        <joint name="P1_3" class="lateral"/>
        <inertial pos="0 0 0" mass="1e-6" diaginertia="1e-12 1e-12 1e-12"/>
        <body name="axial_3" gravcomp="1">
          <joint name="P2_3" class="axial"/>
          <inertial pos="0 0 0" mass="1e-6" diaginertia="1e-12 1e-12 1e-12"/>
          <body name="os_3" gravcomp="1">
            <joint name="R2_3" class="os"/>
            <inertial pos="0 0 0" mass="1e-6" diaginertia="1e-12 1e-12 1e-12"/>
            <site name="os_3" pos="0 0 0" size="0.001"/>
          </body>
        </body>
      </body>
    </frame>

    <!--
      The balloon: 30 mL of water (PHYSICS-NOTES §7), a sphere of diameter (6V/pi)^(1/3) =
      3.86 cm and mass 30 g, resting on the closed inner os (1 mm wall, 10 um into it so that contact exists from the first step).
    -->
    <body name="balloon" pos="0 0 0.0202657">
      <joint name="balloon" type="free" armature="0" damping="100"/>
      <geom name="balloon" class="balloon" type="sphere" size="0.0192757" mass="0.03"/>
      <site name="balloon_center" pos="0 0 0" size="0.001"/>
    </body>
  </worldbody>

  <equality>
    <!-- Eq. 4 for each arm: os on the arm's tip, theta_R2 = -theta_R1. -->
    <connect name="os_on_arm_0" site1="arm_tip_0" site2="os_0"/>
    <joint name="r2_follows_r1_0" joint1="R2_0" joint2="R1_0" polycoef="0 -1 0 0 0"/>
    <connect name="os_on_arm_1" site1="arm_tip_1" site2="os_1"/>
    <joint name="r2_follows_r1_1" joint1="R2_1" joint2="R1_1" polycoef="0 -1 0 0 0"/>
    <connect name="os_on_arm_2" site1="arm_tip_2" site2="os_2"/>
    <joint name="r2_follows_r1_2" joint1="R2_2" joint2="R1_2" polycoef="0 -1 0 0 0"/>
    <connect name="os_on_arm_3" site1="arm_tip_3" site2="os_3"/>
    <joint name="r2_follows_r1_3" joint1="R2_3" joint2="R1_3" polycoef="0 -1 0 0 0"/>
  </equality>

  <sensor>
    <!--
      The balloon's contacts (walls and uterine segment, at most 8), nearest first: found,
      force (normal first, contact frame), dist. The summary's contact force and penetration
      come from here, so that batched runs read them from sensordata like single ones.
    -->
    <contact name="balloon_contacts" geom1="balloon" num="8" data="found force dist"
             reduce="mindist"/>
  </sensor>

  <actuator>
    <!--
      The catheter's traction on the balloon: 0.5 kg x 9.81 = 4.905 N (main text), along the
      canal axis (gear in the catheter frame; traction_angle_deg tilts it towards arm 0).
    -->
    <motor name="traction" site="balloon_center" refsite="catheter" gear="0 0 -1 0 0 0"
           ctrlrange="0 100"/>
    <!-- Tip-traction check mode: a quarter of the traction on each arm's P2 (Eq. 6, row 2). -->
    <motor name="tip_traction_0" joint="P2_0" gear="1" ctrlrange="0 100"/>
    <motor name="tip_traction_1" joint="P2_1" gear="1" ctrlrange="0 100"/>
    <motor name="tip_traction_2" joint="P2_2" gear="1" ctrlrange="0 100"/>
    <motor name="tip_traction_3" joint="P2_3" gear="1" ctrlrange="0 100"/>
  </actuator>
</mujoco>
