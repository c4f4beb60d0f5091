<!--
  The phantom's hardware, as the virtual bench simulates it (cervixmj/phantom/bench.py,
  docs/phantom-bench.md): the four quarter arms of cervix_full.xml (Smith 2013, Theor Biol
  Med Model 10:58, "Future work": four quarter models in a compliant covering), with the
  tissue's springs and dampers taken out and a geared motor at each arm's pin joint R1 and
  lateral slide P1 in their place. The motors are torque sources: the bench's drives
  compute the PD law tau = tau_ff - K (q - q_ref) - B qdot at 1 kHz from the controller's
  last command and apply it through these actuators.

  The mechanism has its true inertia (no armature regularisation, unlike the cervix models):
  the only armature is the motors' rotor inertia reflected through their gears,
  J_rotor x gear^2, which is what a geared motor adds to the joint it drives.

  Frame and geometry as in cervix_full.xml: z up along the canal axis (gravity -z), the
  inner os at z = 0, arm k in the vertical plane at azimuth 90k degrees, its x pointing away
  from the axis; link l = 2.25 cm (Table 1's wall thickness), anchor at radius l (s_init = 0).
  SI units. This file loads on its own (the bench then drives it through its actuators).
-->
<mujoco model="phantom_bench">
  <compiler angle="degree" autolimits="true"/>

  <!--
    0.5 ms physics steps: two per 1 kHz control cycle, the drive's torque held over the cycle
    (zero-order hold, as a PWM amplifier holds it). The motors' time constant against the
    emulated damping, J / B1, is 12 ms at a 30 s induction; 0.25 ms steps moved the bench's
    dilation by under 0.01 % of full dilation, 1 ms steps by 0.02 % (docs/phantom-bench.md).
    No joint damping anywhere: the drives emulate it.
  -->
  <option timestep="0.0005" integrator="implicitfast" gravity="0 0 -9.81" solver="Newton"
          iterations="50" tolerance="1e-10"/>

  <default>
    <!--
      The linkage is rigid metal: the loop-closing equalities are nearly hard (solimp
      0.9999) with a 2 ms time constant (4 physics steps; MuJoCo's constraints need at least
      two). The cervix models' 20 ms relies on their large armature; here the passive
      carriages are light.
    -->
    <equality solref="0.002 1" solimp="0.9999 0.9999 0.001"/>
    <default class="pin">
      <!--
        R1 motor: rotor inertia 1e-8 kg m^2 (0.1 g cm^2, a 10-13 mm coreless DC motor) through
        a 100:1 gearhead: 1e-8 x 100^2 = 1e-4 kg m^2 reflected. That is 88 times the arm's own
        inertia about R1 (m l^2 / 3 = 1.14e-6 kg m^2) and what makes the 1 kHz damper stable:
        the drive's damping B1 acts one cycle late, stable while B1 h / J < 1 and free of
        ringing while B1 h / J < 1/4, i.e. B1 < 0.025 N m s/rad (docs/phantom-bench.md).
      -->
      <joint type="hinge" axis="0 -1 0" damping="0" stiffness="0" armature="1e-4"/>
    </default>
    <default class="os">
      <!-- R2: a passive pin; no motor, no damping. -->
      <joint type="hinge" axis="0 -1 0" damping="0" armature="0"/>
    </default>
    <default class="lateral">
      <!--
        P1 motor: the same motor driving the lateral carriage through a 1 mm capstan drum
        (gear 1 / 1 mm = 1000 rad/m): 1e-8 x 1000^2 = 0.01 kg reflected.
      -->
      <joint type="slide" axis="1 0 0" damping="0" stiffness="0" armature="0.01"/>
    </default>
    <default class="axial">
      <!-- P2: a passive vertical carriage; no motor, no damping. -->
      <joint type="slide" axis="0 0 -1" damping="0" armature="0"/>
    </default>
    <default class="motor">
      <!--
        A torque source: ctrl is the motor's torque (N m), the gear multiplies it into the
        joint. forcerange is the motor's torque limit, 2 mN m (a 10-13 mm coreless DC motor's
        stall-class torque): 0.2 N m at R1 through 100:1, 2 N on P1 through the 1 mm drum.
        The largest the accelerated inductions need: 0.03 N m at R1 (the traction's moment
        1.23 N x l), docs/phantom-bench.md.
      -->
      <motor forcerange="-0.002 0.002" ctrlrange="-0.002 0.002"/>
    </default>
    <default class="visual">
      <geom contype="0" conaffinity="0" group="1"/>
    </default>
  </default>

  <asset>
    <material name="arm" rgba="0.7 0.7 0.75 1"/>
    <material name="motor" rgba="0.2 0.2 0.25 1"/>
    <material name="carriage" rgba="0.3 0.5 0.8 0.8"/>
  </asset>

  <worldbody>
    <geom name="canal_axis" class="visual" type="cylinder" fromto="0 0 0.01 0 0 -0.0225"
          size="0.0005" rgba="0.2 0.2 0.2 0.4"/>

    <!-- The four arms: one written here, turned by 90 degrees per copy (names get "_k"). -->
    <replicate count="4" euler="0 0 90" sep="_">
      <!-- R1: the anchor at radius l + s_init = 2.25 cm (Eq. 4), the R1 motor's output shaft. -->
      <body name="arm" pos="0.0225 0 0">
        <geom name="r1_motor" class="visual" type="cylinder" fromto="0 0.004 0 0 0.012 0"
              size="0.006" material="motor"/>
        <joint name="R1" class="pin"/>
        <!--
          The arm: a quarter of the 0.027 kg cervix at the link's centre, J_zz = m l^2 / 12
          (Eq. 5; the link of cervix_full.xml). On the phantom this is the arm's own mass:
          the paper keeps it for electromechanical models.
        -->
        <inertial pos="-0.01125 0 0" mass="0.00675" diaginertia="2.84766e-10 2.84766e-7 2.84766e-7"/>
        <geom name="link" class="visual" type="capsule" fromto="0 0 0 -0.0225 0 0" size="0.002"
              material="arm"/>
        <site name="arm_tip" pos="-0.0225 0 0" size="0.001"/>
      </body>
      <!--
        The carriages of P1 (lateral, the P1 motor's) and P2 (axial), and the os pin R2.
        They are 1 g of aluminium each, counterweighted (gravcomp 1): the 2 g that P2 carries
        would add 1.6 % to the 125 g a quarter of the traction is, and the cervix models'
        helpers are weightless too. Their mass keeps the loop closure stiff against the
        traction that acts on P2 (the cervix models' 1 mg helpers need armature, or with the
        true inertia a loop closure as stiff as one step, for that).
      -->
      <body name="lateral" gravcomp="1">
        <joint name="P1" class="lateral"/>
        <inertial pos="0 0 0" mass="0.001" diaginertia="1e-8 1e-8 1e-8"/>
        <geom name="p1_carriage" class="visual" type="box" size="0.003 0.003 0.001" material="carriage"/>
        <body name="axial" gravcomp="1">
          <joint name="P2" class="axial"/>
          <inertial pos="0 0 0" mass="0.001" diaginertia="1e-8 1e-8 1e-8"/>
          <body name="os" gravcomp="1">
            <joint name="R2" class="os"/>
            <inertial pos="0 0 0" mass="0.001" diaginertia="1e-8 1e-8 1e-8"/>
            <geom name="os" class="visual" type="sphere" size="0.0015" material="carriage"/>
            <site name="os" pos="0 0 0" size="0.001"/>
          </body>
        </body>
      </body>
    </replicate>
  </worldbody>

  <equality>
    <!-- Eq. 4 for each arm, as in cervix_full.xml: the os on the arm's tip, theta_R2 = -theta_R1. -->
    <connect name="os_on_arm" site1="arm_tip" site2="os"/>
    <joint name="r2_follows_r1" joint1="R2" joint2="R1" polycoef="0 -1 0 0 0"/>
  </equality>

  <actuator>
    <!-- The eight motors (replicated per arm: motor_R1_k, motor_P1_k). -->
    <motor name="motor_R1" class="motor" joint="R1" gear="100"/>
    <motor name="motor_P1" class="motor" joint="P1" gear="1000"/>
    <!--
      The load: a quarter of the catheter's traction on each os (the paper's load, Eq. 6
      row 2; the full model's tip device), programmed by the bench along the induction's
      ramp. On the phantom a cable from each os to one catheter weight, ramped in by a
      load actuator; ctrl in N.
    -->
    <motor name="load" joint="P2" gear="1" ctrlrange="0 10"/>
  </actuator>
</mujoco>
