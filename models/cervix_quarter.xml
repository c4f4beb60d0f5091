<!--
  One quarter of the cervix in pre-labour, after Smith 2013 (Theor Biol Med Model 10:58):
  a spring-loaded double pin-joint (R1, R2), double sliding-joint (P1, P2) mechanism.
  See models/README.md for how each element follows from the paper's equations.

  Frame: x points radially outwards from the canal axis, z points up (against gravity),
  the arm lies in the x-z plane and all hinges turn about -y. SI units (m, kg, s, N).
  This file is the default variant (Table 1); cervixmj/model.py rebuilds any other
  parameter set from it with mujoco.MjSpec. It is the mechanism only: the traction on P2
  (Eq. 6, row 2) is the `tip` device, a motor that cervixmj adds with mujoco.MjSpec, and
  the lights and cameras are in scene_quarter.xml, which includes this file.
-->
<mujoco model="cervix_quarter">
  <compiler angle="radian" autolimits="true"/>

  <!--
    discrete: joint stiffness (the controlled K1, K2), damping and the loop-closing
    equality rows are all implicit, so hour-long inductions run at a 10 s step
    (accuracy against the reference ODE: docs/numerics.md).
    Table 1: gravity -9.81 m/s^2, pointing down, along the traction.
  -->
  <option timestep="10" integrator="discrete" gravity="0 0 -9.81" solver="Newton"
          iterations="50" tolerance="1e-12"/>

  <default>
    <!--
      Inertia regularisation (docs/physics.md §5, models/README.md): the sliders and R2 carry
      no mass in the paper, and the arm's real inertia (1.1e-6 kg m^2) against B1 = 10 N m s/rad
      is a 1e-7 s time constant that no hour-scale step resolves. Armature (reflected inertia,
      no weight) gives each joint the time constant tau = 0.05 s against the arm's damping:
      tau B1 = 0.5 kg m^2 on the hinges, tau B1 / l^2 = 987.6543 kg on the sliders (the arm's
      damping seen at its tip). The sliders' armature also sets how stiffly MuJoCo's soft
      loop closure holds (violation ~ 1e-4 F h^2 / armature). Error vs the reference ODE:
      tests/test_reference_agreement.py.
    -->
    <joint armature="0.5"/>
    <default class="slider">
      <joint type="slide" armature="987.6543"/>
    </default>
    <!-- Loop closure: nearly hard (solimp 0.9999) with a short time constant. -->
    <equality solref="0.02 1" solimp="0.9999 0.9999 0.001"/>
    <default class="visual">
      <geom contype="0" conaffinity="0" group="1"/>
    </default>
  </default>

  <asset>
    <material name="tissue" rgba="0.85 0.45 0.45 1"/>
    <material name="anchor" rgba="0.35 0.35 0.4 1"/>
    <material name="slider" rgba="0.3 0.5 0.8 0.6"/>
  </asset>

  <worldbody>
    <!-- Canal axis: the line the traction pulls along. -->
    <geom name="canal_axis" class="visual" type="cylinder" fromto="0 0 0.01 0 0 -0.04"
          size="0.0005" rgba="0.2 0.2 0.2 0.5"/>

    <!-- R1: anchor to the lower uterus / endopelvic fascia, at radius l + s_init (Eq. 4). -->
    <body name="arm" pos="0.0225 0 0">
      <geom name="anchor" class="visual" type="sphere" size="0.002" material="anchor"/>
      <!-- Table 1: pin joint damping B1 = 10 N m s/rad; K1 is set by the controller. -->
      <joint name="R1" type="hinge" axis="0 -1 0" damping="10" stiffness="0"/>
      <!--
        Link of length l = 2.25 cm (Table 1 wall thickness) pointing to the canal axis.
        Mass: a quarter of the 0.027 kg cervix (main text; Table 1's 0.07 kg is a typo,
        docs/physics.md §2), at the link's centre; J_zz = m l^2 / 12 = 2.85e-7 kg m^2 (Eq. 5,
        Table 1's 2.9e-7).
      -->
      <inertial pos="-0.01125 0 0" mass="0.00675" diaginertia="2.84766e-10 2.84766e-7 2.84766e-7"/>
      <geom name="link" class="visual" type="capsule" fromto="0 0 0 -0.0225 0 0" size="0.003"
            material="tissue"/>
      <site name="arm_tip" pos="-0.0225 0 0" size="0.001"/>
    </body>

    <!--
      P1: lateral slide across the canal; its position is the opening radius s_P1.
      The sliders and the os are massless in Eq. 5: each carries a 1 mg placeholder that
      MuJoCo needs on a moving body, with its weight removed by gravcomp.
    -->
    <body name="lateral" pos="0 0 0" gravcomp="1">
      <!-- Table 1: sliding joint damping B2 = 10 N s/m; K2 is set by the controller,
           springref 0 = s_init (Eq. 6, first row: K2 s_init - K2 s_P1). -->
      <joint name="P1" class="slider" axis="1 0 0" damping="10" stiffness="0" springref="0"/>
      <inertial pos="0 0 0" mass="1e-6" diaginertia="1e-12 1e-12 1e-12"/>
      <!-- P2: axial slide along gravity; its position is the effacement s_P2. -->
      <body name="axial" gravcomp="1">
        <joint name="P2" class="slider" axis="0 0 -1"/>
        <inertial pos="0 0 0" mass="1e-6" diaginertia="1e-12 1e-12 1e-12"/>
        <!-- R2: the inner os, where the balloon's traction acts. -->
        <body name="os" gravcomp="1">
          <joint name="R2" type="hinge" axis="0 -1 0"/>
          <inertial pos="0 0 0" mass="1e-6" diaginertia="1e-12 1e-12 1e-12"/>
          <geom name="os" class="visual" type="sphere" size="0.0015" material="slider"/>
          <site name="os" pos="0 0 0" size="0.001"/>
        </body>
      </body>
    </body>
  </worldbody>

  <equality>
    <!-- Eq. 4, rows 1-2: the link's tip is the os (closes the loop R1-link-R2-P2-P1). -->
    <connect name="os_on_arm" site1="arm_tip" site2="os"/>
    <!-- Eq. 4, row 3: sin(theta_R1 + theta_R2) = 0, i.e. theta_R2 = -theta_R1. -->
    <joint name="r2_follows_r1" joint1="R2" joint2="R1" polycoef="0 -1 0 0 0"/>
  </equality>
</mujoco>
