<!--
  The full cervix: four quarter arms of Smith 2013 (Theor Biol Med Model 10:58) around the
  canal. The paper models one quarter and proposes four quarters "wrapped in a compliant
  covering" for a 3-D phantom. This file is the mechanism only: what pushes on it (the
  rigid balloon of models/rigid_balloon.xml and its traction, or the tip traction on each
  arm's P2) is a device that cervixmj attaches with mujoco.MjSpec, and the lights and
  cameras are in scene_full.xml, which includes this file.
  See models/README.md for each value's source and every deviation.

  Frame: z up along the canal axis (gravity -z), the inner os at z = 0, the outer end of the
  canal at z = -cervix_length. Arm k lies in the vertical plane at azimuth 90k degrees; in
  its own frame x points away from the axis, exactly as in cervix_quarter.xml. SI units.
  This file is the default variant (Table 1, cervix_length_cm = 2.25); cervixmj/model.py
  rebuilds any other parameter set from it with mujoco.MjSpec.
-->
<mujoco model="cervix_full">
  <compiler angle="degree" autolimits="true"/>

  <!-- As in cervix_quarter.xml: implicit springs, dampers and constraint rows. -->
  <option timestep="10" integrator="discrete" gravity="0 0 -9.81" solver="Newton"
          iterations="50" tolerance="1e-12" cone="elliptic">
    <!--
      Contact numerics for the balloon devices (docs/physics.md §8, docs/full-model.md):
      refsafe off and wall solref 0.001 s make each contact remove its overlap within one
      step (the rigid limit, stable under discrete), so a balloon resting on the walls ends
      every step slightly inside them and its contacts persist into the next step. With refsafe on, the
      softened rows let the walls retreat from under the balloon, the contact is lost, and
      the next 10 s step carries the balloon straight through. Elliptic cones keep
      frictional contacts just as persistent (pyramidal ones separated at once).
    -->
    <flag refsafe="disable"/>
  </option>

  <default>
    <!-- Inertia regularisation, as in cervix_quarter.xml (tau = 0.05 s against B1). -->
    <joint armature="0.5"/>
    <!-- Loop closure: nearly hard (solimp 0.9999) with a short time constant. -->
    <equality solref="0.02 1" solimp="0.9999 0.9999 0.001"/>
    <default class="pin">
      <!-- Table 1: B1 = 10 N m s/rad; K1 is written by the controller. -->
      <joint type="hinge" axis="0 -1 0" damping="10" stiffness="0"/>
    </default>
    <default class="os">
      <joint type="hinge" axis="0 -1 0"/>
    </default>
    <default class="lateral">
      <!-- Table 1: B2 = 10 N s/m; K2 is written by the controller; springref 0 = s_init. -->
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
        os, 1.1 l wide on each side, so that the four plates overlap at the corners and form
        a closed (square) funnel: with four bare links a balloon slips sideways between them
        (docs/full-model.md). Its inner face lies on the link line (the paper's canal
        surface), its 1 cm thickness (2 arm_radius_cm) outside the lumen, so that the
        dilation is the lumen a device meets. The os edge is a capsule "rim" of the plate's
        radius (5 mm) along the plate's tip: box edges give contact normals tens of degrees
        off, and on a 1 mm rim a deformable balloon's mesh hung by its vertices, so that
        when it left depended on the timestep (docs/full-model.md).
        Plates and rims collide only with a device's geoms (bit 2), never with each other.
        friction 0: the device alone sets the pair's coefficient (MuJoCo takes the larger of
        the two geoms'). solimp 0.9999: nearly hard, mixed with the balloon's own.
      -->
      <geom type="box" contype="2" conaffinity="0" condim="1" friction="0 0 0"
            solref="0.001 1" solimp="0.9999 0.9999 0.001" material="wall" group="2"/>
    </default>
    <default class="uterus">
      <!--
        The lower uterine segment around the balloon: four static plates rising at 75
        degrees from the anchor ring, 8 cm long. Without them an off-axis pull slides the
        balloon sideways off the closed os (the arms are flat at the start). 75 degrees
        leaves room for any balloon up to 1.30 l in radius (105 mL); at 60 degrees the wedge
        of the default pull narrowed an 80 mL deformable balloon only to 4.68 cm, and the
        4.5 cm anchor ring held it for good (docs/full-model.md).
      -->
      <geom type="box" size="0.04 0.08 0.001" contype="2" conaffinity="0" condim="1"
            friction="0 0 0" solref="0.001 1" solimp="0.9999 0.9999 0.001"
            material="uterus" group="2"/>
    </default>
  </default>

  <asset>
    <material name="tissue" rgba="0.85 0.45 0.45 1"/>
    <material name="anchor" rgba="0.35 0.35 0.4 1"/>
    <material name="wall" rgba="0.85 0.45 0.45 0.25"/>
    <material name="uterus" rgba="0.75 0.55 0.55 0.15"/>
  </asset>

  <worldbody>
    <!-- Canal axis, the line the catheter pulls along, from the inner to the outer os. -->
    <geom name="canal_axis" class="visual" type="cylinder" fromto="0 0 0 0 0 -0.0225"
          size="0.0005" rgba="0.2 0.2 0.2 0.4"/>
    <!-- The outer end of the canal (cervix_length_cm = 2.25, as the paper assumes). -->
    <site name="external_os" pos="0 0 -0.0225" type="cylinder" size="0.026 0.0002"
          rgba="0.3 0.3 0.3 0.25"/>
    <!-- The catheter's line of pull leaves the canal here: the traction's reference frame. -->
    <site name="catheter" pos="0 0 -0.0225" size="0.001"/>

    <!--
      The four arms: the quarter mechanism of cervix_quarter.xml, written once and turned
      by 90 degrees per copy about the canal axis (arm k at azimuth 90k; arm 0 on +x).
      replicate appends "_k" to every name inside it (R1_0 ... R2_3, arm_0, wall_0, ...)
      and replicates the equalities below that refer to them (os_on_arm_k, r2_follows_r1_k).
      Geometry and inertia of one arm: cervix_quarter.xml and models/README.md.
    -->
    <replicate count="4" euler="0 0 90" sep="_">
      <!-- Lower uterine segment above the arm (static): see class "uterus". -->
      <geom name="uterus" class="uterus" pos="0.0338187 0 0.0383782" euler="0 -75 0"/>
      <!-- R1: the anchor at radius l + s_init (Eq. 4); link of length l = 2.25 cm. -->
      <body name="arm" pos="0.0225 0 0">
        <geom name="anchor" class="visual" type="sphere" size="0.002" material="anchor"/>
        <joint name="R1" class="pin"/>
        <!-- A quarter of the 0.027 kg cervix at the link's centre, J_zz = m l^2 / 12 (Eq. 5). -->
        <inertial pos="-0.01125 0 0" mass="0.00675" diaginertia="2.84766e-10 2.84766e-7 2.84766e-7"/>
        <geom name="link" class="visual" type="capsule" fromto="0 0 0 -0.0225 0 0" size="0.002"
              material="tissue"/>
        <geom name="wall" class="wall" pos="-0.01125 0 -0.005" size="0.01125 0.02475 0.005"/>
        <geom name="rim" class="wall" type="capsule" fromto="-0.0225 -0.02475 -0.005 -0.0225 0.02475 -0.005"
              size="0.005"/>
        <site name="arm_tip" pos="-0.0225 0 0" size="0.001"/>
      </body>
      <!-- P1, P2, R2: massless in Eq. 5; 1 mg placeholders whose weight gravcomp removes. -->
      <body name="lateral" gravcomp="1">
        <joint name="P1" class="lateral"/>
        <inertial pos="0 0 0" mass="1e-6" diaginertia="1e-12 1e-12 1e-12"/>
        <body name="axial" gravcomp="1">
          <joint name="P2" class="axial"/>
          <inertial pos="0 0 0" mass="1e-6" diaginertia="1e-12 1e-12 1e-12"/>
          <body name="os" gravcomp="1">
            <joint name="R2" class="os"/>
            <inertial pos="0 0 0" mass="1e-6" diaginertia="1e-12 1e-12 1e-12"/>
            <site name="os" pos="0 0 0" size="0.001"/>
          </body>
        </body>
      </body>
    </replicate>
  </worldbody>

  <equality>
    <!-- Eq. 4 for each arm (replicated with it): os on the arm's tip, theta_R2 = -theta_R1. -->
    <connect name="os_on_arm" site1="arm_tip" site2="os"/>
    <joint name="r2_follows_r1" joint1="R2" joint2="R1" polycoef="0 -1 0 0 0"/>
  </equality>
</mujoco>
