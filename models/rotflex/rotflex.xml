<!--
  Quanser SRV02 rotary servo with the rotary flexible joint module (ours, Apache-2.0).

  The Python builder udesmc/rig/builder.py (MjSpec) is the source of truth; this file
  is its default model written out by hand, and tests/model checks that both compile
  to the same numbers. Paper set of parameters (Suryawanshi, Shendge, Phadke 2016,
  Sec. 6); see README.md for every value's source and derivation.

  Coordinates: joint theta = servo load shaft (with the flexible-joint chassis),
  joint alpha = link deflection relative to the chassis, both about the vertical z
  axis through the load shaft. The arm is horizontal, so gravity does no work.
-->
<mujoco model="rotflex">
  <compiler angle="radian" inertiafromgeom="false"/>

  <!-- 0.5 ms, RK4: the discrete map matches the continuous model to ~1e-9 (docs/assumptions.md) -->
  <option timestep="0.0005" integrator="RK4"/>

  <default>
    <default class="rotflex">
      <joint type="hinge" axis="0 0 1"/>
      <site size="0.003"/>
      <default class="visual">
        <geom contype="0" conaffinity="0" group="2" mass="0"/>
      </default>
    </default>
  </default>

  <asset>
    <material name="servo_black" rgba="0.15 0.15 0.18 1"/>
    <material name="gear_metal" rgba="0.7 0.7 0.72 1"/>
    <material name="module_blue" rgba="0.2 0.3 0.6 1"/>
    <material name="arm_orange" rgba="0.85 0.55 0.1 1"/>
  </asset>

  <worldbody>
    <!-- Fixed base: the SRV02 body (visual only) -->
    <body name="base" childclass="rotflex" pos="0 0 0.05">
      <geom class="visual" type="box" size="0.07 0.06 0.05" material="servo_black"/>
      <!-- Load gear + flexible-joint chassis -->
      <body name="chassis" pos="0 0 0.06">
        <!-- J_eq = 0.00258 kg m^2 about z (paper Sec. 6); mass 0.3 kg is nominal and does not enter the dynamics -->
        <inertial pos="0 0 0" mass="0.3" diaginertia="0.00129 0.00129 0.00258"/>
        <!-- B_eq = 0.004 N m s/rad: not printed in the paper; reproduces F1 = 28.24 (docs/paper-errata.md, docs/assumptions.md) -->
        <joint name="theta" damping="0.004"/>
        <geom class="visual" type="cylinder" size="0.03 0.01" material="gear_metal"/>
        <geom class="visual" type="box" size="0.02 0.045 0.004" pos="0.015 0 0.012" material="module_blue"/>
        <!-- Link arm, 11.75 in long (config_rotflex.m) -->
        <body name="link" pos="0 0 0.02">
          <!-- J_arm = 0.00352 kg m^2 about the pivot (paper Sec. 6): mass 0.064 kg (config_rotflex.m) at l/2 = 0.149225 m,
               so the inertia about the centre of mass is J_arm - m (l/2)^2 = 0.00209484156 -->
          <inertial pos="0.149225 0 0" mass="0.064" diaginertia="2.09484156e-06 0.00209484156 0.00209484156"/>
          <!-- K_stiff = 1.248 N m/rad (paper Sec. 6); B_arm = 0 (config_rotflex.m) -->
          <joint name="alpha" stiffness="1.248"/>
          <geom class="visual" type="box" size="0.149225 0.0095 0.0016" pos="0.149225 0 0" material="arm_orange"/>
          <site name="link_tip" pos="0.29845 0 0" size="0.004"/>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <!-- Control = motor voltage V. Motor-shaft force eta_m eta_g K_t/R_m (V - K_m K_g theta'), times gear K_g = 70 at the load:
         gain = 0.69 * 0.90 * 0.00767 / 2.6 = 0.00183195 N m/V, bias = -gain * K_m = -1.40510565e-05 N m s/rad per motor rad/s
         (eta_m, eta_g, K_t, K_g, R_m: paper Sec. 6; K_m = 0.00767: Quanser config code, reproduces F1).
         ctrlrange: +-10 V DAC limit (Quanser rotflex setup script). -->
    <general name="motor" joint="theta" gear="70" ctrllimited="true" ctrlrange="-10 10"
             gainprm="0.00183195" biastype="affine" biasprm="0 0 -1.40510565e-05"/>
  </actuator>

  <sensor>
    <jointpos name="theta" joint="theta"/>
    <jointpos name="alpha" joint="alpha"/>
    <jointvel name="theta_dot" joint="theta"/>
    <jointvel name="alpha_dot" joint="alpha"/>
    <actuatorfrc name="motor_torque" actuator="motor"/>
    <jointactuatorfrc name="load_torque" joint="theta"/>
  </sensor>

  <keyframe>
    <key name="rest" qpos="0 0" qvel="0 0"/>
  </keyframe>
</mujoco>
