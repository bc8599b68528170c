<!--
  One joint: a rigid load of 0.5 kg m^2 about the joint driven by the DC motor of
  plant_fmu/dc_motor (maxon EC 45 flat 70 W, 24 V winding, behind a 160:1, 75 % gearhead),
  written in MJCF so that MuJoCo alone simulates what the FMU does with internal_load = true,
  J_load = 0.5. The actuator's control is the supply voltage (run the plant with
  command_mode = "voltage"). The numbers below are derived from the FMU's defaults (motor.c,
  motor_defaults; tests/test_fmu_load.py recomputes them from the modelDescription):

    R = 0.573 Ohm, L = 0.301 mH, K_t = K_b = 0.0404 N m/A, J_m = 1.81e-5 kg m^2,
    B_m = 9.300e-6 N m s/rad, T_c = 5.454e-3 N m, N = 160, eta = 0.75, I_max = 15 A.

  Joint side (the FMU's load equation (eta N^2 J_m + J_load) q'' = eta N K_t i
  - eta N (B_m N q' + T_c sign q') + tau_ext, multiplied out):
    armature     = eta J_m N^2          = 0.34752 kg m^2   (rotor inertia through the gear)
    damping      = eta N^2 B_m          = 0.1785664 N m s/rad
    frictionloss = eta N T_c            = 0.65448 N m       (MuJoCo's soft dry friction)
  Armature circuit L di/dt = V - R i - K_b N q': the activation is the supply voltage
  filtered with the electrical time constant (dyntype filterexact, exact for a held
  control), tau_e = L / R = 0.5253054 ms, and the torque eta N K_t i is
    force = eta N K_t / R * act - eta N^2 K_t K_b / R * q'
          = 8.460733 * act - 54.690178 * q'          (gainprm, affine biasprm).
  This reads the back-EMF without the filter, i = (V_f - K_b N q')/R instead of
  (V - K_b N q')_f / R: the difference is tau_e q'' in the speed term, equivalent to
  eta N^2 K_t K_b L / R^2 = 0.0287 kg m^2 of extra inertia (3.4 % of the 0.8475 total);
  the FMU solves the full circuit exactly. actearly: the force of a step uses the activation
  at its end, so the voltage of step k acts within step k as in the FMU. forcerange is the
  torque at the drive's current limit, eta N K_t I_max = 72.72 N m (the FMU lowers the
  voltage instead; the same limit on the torque).

  The load's centre of mass is on the joint axis, so gravity does no work (the FMU's load
  has no gravity either). implicitfast integrates the large back-EMF damping implicitly.
-->
<mujoco model="one_joint_load">
  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>
  <option timestep="0.001" gravity="0 0 -9.81" integrator="implicitfast"/>

  <worldbody>
    <light pos="0 -2 2" dir="0 1 -1"/>
    <body name="load" pos="0 0 0">
      <joint name="joint1" type="hinge" axis="0 -1 0" limited="false" armature="0.34752"
             damping="0.1785664" frictionloss="0.65448"/>
      <inertial pos="0 0 0" mass="2.0" diaginertia="0.3 0.5 0.3"/>
      <geom type="cylinder" size="0.3 0.02" euler="1.5707963267948966 0 0" mass="0"
            contype="0" conaffinity="0" rgba="0.2 0.5 0.8 1"/>
      <site name="ee" pos="0.3 0 0" size="0.015" rgba="1 0 0 1"/>
    </body>
  </worldbody>

  <actuator>
    <general name="motor1" joint="joint1" dyntype="filterexact" dynprm="0.0005253054"
             actearly="true" gaintype="fixed" gainprm="8.460733" biastype="affine"
             biasprm="0 0 -54.690178" forcerange="-72.72 72.72"/>
  </actuator>
</mujoco>
