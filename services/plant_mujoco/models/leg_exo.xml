<!--
  Lower-limb exoskeleton leg in the sagittal plane (x forward, z up) with the series elastic
  module of the EIMC paper (003_*, section 2, Table 2: K_e = 60.2 Nm/rad, max. deflection
  0.087 rad) between each motor and its joint.

  Joints: hip and knee (the link joints) and, for each, a motor-side joint hip_motor /
  knee_motor on a rotor body sharing the link joint's axis. A fixed tendon per joint,
  length q_link - q_motor, with stiffness 60.2 and rest length 0, is the elastic module:
  it applies -60.2 (q_link - q_motor) to the link and the opposite to the rotor, so the
  module's deflection is q_motor - q_link and the torque it passes on is 60.2 times that.
  The two motors act on the motor-side joints only (nu = 2 < nv = 4).

  Angles are flexion-positive, as in services/human/leg.py: at q = 0 the leg hangs along -z;
  the hip axis is -y (flexion swings the foot forward, +x), the knee axis +y (flexion swings
  the shank back).

  Assumed (the paper gives no numbers): exoskeleton thigh link 2.0 kg, shank link 1.5 kg,
  both 0.45 m long with the centre of mass at mid-length; motor-side inertia (rotor through
  the gearing) 0.01 kg m^2 as joint armature, with 0.2 N m s/rad of viscous gear friction so
  the rotor-spring mode (about 12 Hz) is damped. The rotor bodies carry a token 0.05 kg on
  the axis (MuJoCo needs moving bodies to have mass); on the axis it adds no gravity torque.
  No contacts or joint limits; Euler, because the runtime splits steps into mj_step1/2.

  Everything hangs from one fixed "pelvis" body because pinocchio's MJCF parser (which the
  controller's model comes from) reads a single tree under the worldbody and wants an inertia
  on every body; the pelvis has no joint, so MuJoCo welds it to the world and its mass moves
  nothing.
-->
<mujoco model="leg_exo">
  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>
  <option timestep="0.001" gravity="0 0 -9.81" integrator="Euler"/>

  <default>
    <joint type="hinge" limited="false" damping="0" armature="0" frictionloss="0"/>
    <geom contype="0" conaffinity="0" mass="0" group="1"/>
    <default class="rotor">
      <joint armature="0.01" damping="0.2"/>
    </default>
  </default>

  <worldbody>
    <light pos="1 -2 1" dir="-0.5 1 -0.5"/>
    <body name="pelvis" pos="0 0 0">
      <inertial pos="0 0 0" mass="1.0" diaginertia="0.01 0.01 0.01"/>
      <body name="hip_rotor" pos="0 0 0">
        <joint name="hip_motor" class="rotor" axis="0 -1 0"/>
        <inertial pos="0 0 0" mass="0.05" diaginertia="1e-5 1e-5 1e-5"/>
        <geom type="cylinder" size="0.04 0.02" euler="1.5707963267948966 0 0" rgba="0.3 0.3 0.3 1"/>
      </body>
      <body name="thigh" pos="0 0 0">
        <joint name="hip" axis="0 -1 0"/>
        <inertial pos="0 0 -0.225" mass="2.0" diaginertia="0.034 0.034 0.002"/>
        <geom type="capsule" fromto="0 0 0 0 0 -0.45" size="0.03" rgba="0.2 0.5 0.8 1"/>
        <site name="thigh_cuff" pos="0 0 -0.225" size="0.02"/>
        <body name="knee_rotor" pos="0 0 -0.45">
          <joint name="knee_motor" class="rotor" axis="0 1 0"/>
          <inertial pos="0 0 0" mass="0.05" diaginertia="1e-5 1e-5 1e-5"/>
          <geom type="cylinder" size="0.035 0.02" euler="1.5707963267948966 0 0"
                rgba="0.3 0.3 0.3 1"/>
        </body>
        <body name="shank" pos="0 0 -0.45">
          <joint name="knee" axis="0 1 0"/>
          <inertial pos="0 0 -0.225" mass="1.5" diaginertia="0.0253 0.0253 0.0015"/>
          <geom type="capsule" fromto="0 0 0 0 0 -0.45" size="0.025" rgba="0.8 0.5 0.2 1"/>
          <site name="shank_cuff" pos="0 0 -0.225" size="0.02"/>
          <site name="ee" pos="0 0 -0.45" size="0.015" rgba="1 0 0 1"/>
        </body>
      </body>
    </body>
  </worldbody>

  <tendon>
    <fixed name="hip_sea" stiffness="60.2" springlength="0">
      <joint joint="hip" coef="1"/>
      <joint joint="hip_motor" coef="-1"/>
    </fixed>
    <fixed name="knee_sea" stiffness="60.2" springlength="0">
      <joint joint="knee" coef="1"/>
      <joint joint="knee_motor" coef="-1"/>
    </fixed>
  </tendon>

  <actuator>
    <motor name="hip_motor" joint="hip_motor" gear="1"/>
    <motor name="knee_motor" joint="knee_motor" gear="1"/>
  </actuator>
</mujoco>
