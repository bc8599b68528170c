<!--
  ATDIC 2-DoF arm (ATDIC paper, section 3.1): m1 = m2 = 3.5 kg, l1 = l2 = 0.52 m,
  d1 = d2 = 0.25 m (joint to link centre of mass), I1 = 1.3, I2 = 1.9 kg m^2 (about the
  centre of mass, about the joint axis).

  The arm moves in the vertical x-z plane. At q = 0 both links lie along +x; the hinge axes
  are -y so that a positive angle turns +x towards +z (lifts the arm), which makes the
  paper's G(q) = [m1 d1 g cos q1 + m2 g (d2 cos(q1+q2) + l1 cos q1), m2 d2 g cos(q1+q2)]
  hold with q measured from the horizontal.

  Inertia is explicit on each body (the geoms are for the viewer only and contribute no
  mass). The diagonal inertia is (Ixx, Iyy, Izz) in the link frame, x along the link and
  y the joint axis: Iyy is the paper's value, Izz = Iyy (a planar link) and Ixx = 0.05 is
  small but keeps every triangle inequality strict. Neither Ixx nor Izz enters the planar
  dynamics.

  No contacts, damping, armature, friction or joint limits; torque limits are the plant's
  job, so the motors have no ctrlrange. Euler integration, because the runtime splits each
  step into mj_step1 / mj_step2, which RK4 does not support.
-->
<mujoco model="atdic_arm">
  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>
  <option timestep="0.001" gravity="0 0 -9.81" integrator="Euler"/>

  <default>
    <joint type="hinge" axis="0 -1 0" limited="false" damping="0" armature="0"
           frictionloss="0"/>
    <geom contype="0" conaffinity="0" mass="0" group="1"/>
  </default>

  <worldbody>
    <light pos="0 -2 2" dir="0 1 -1"/>
    <geom name="base" type="cylinder" size="0.05 0.04" pos="0 0 0" euler="1.5707963267948966 0 0"
          rgba="0.3 0.3 0.3 1"/>
    <body name="link1" pos="0 0 0">
      <joint name="joint1"/>
      <inertial pos="0.25 0 0" mass="3.5" diaginertia="0.05 1.3 1.3"/>
      <geom name="link1" type="capsule" fromto="0 0 0 0.52 0 0" size="0.025"
            rgba="0.2 0.5 0.8 1"/>
      <body name="link2" pos="0.52 0 0">
        <joint name="joint2"/>
        <inertial pos="0.25 0 0" mass="3.5" diaginertia="0.05 1.9 1.9"/>
        <geom name="link2" type="capsule" fromto="0 0 0 0.52 0 0" size="0.02"
              rgba="0.8 0.5 0.2 1"/>
        <site name="ee" pos="0.52 0 0" size="0.015" rgba="1 0 0 1"/>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="motor1" joint="joint1" gear="1"/>
    <motor name="motor2" joint="joint2" gear="1"/>
  </actuator>
</mujoco>
