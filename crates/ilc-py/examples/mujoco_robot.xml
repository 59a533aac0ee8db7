<!--
  The warehouse robot of the ilc seed as a MuJoCo model: "a machine nobody modelled" for the
  learning laws (crates/ilc-py/examples/mujoco_robot.py drives it).

  One body on two slide joints (x, y) in the horizontal plane (gravity is along z and does not
  act on either joint; no geom collides). Per axis:

      ṗ = v,   M v̇ = f − c v − (dry friction),   τ ḟ = u − f,   output p

  M = 1.25 kg          the seed's actual velocity gain 0.8 = 1/M
  c = 0.2 N·s/m        joint damping (viscous)
  F_c = 0.05 N         joint frictionloss (MuJoCo's dry friction: a soft constraint whose force is
                       bounded by F_c, not an exact Coulomb stick-slip: 0.04 N held for 10 s
                       creeps 0.3 mm where Coulomb friction would hold the body still)
  τ = 0.01 s           the force actuator's first-order lag: dyntype "filter" is τ ẇ = u − w on the
                       actuator's activation w, gain 1 and no bias, so the force is f = w
                       (actearly="false", the default: the force of a physics step is the
                       activation at its start; see mujoco_robot.py's docstring for the variants)
  |u| ≤ 40 N           ctrlrange, the hardware limit: MuJoCo clamps ctrl to it before the dynamics

  Physics timestep 1 ms (the control period is 50 ms: the script holds u over 50 steps),
  Euler integrator (semi-implicit, damping implicit), no contacts.
-->
<mujoco model="ilc-warehouse-robot">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="Euler" gravity="0 0 -9.81">
    <flag contact="disable"/>
  </option>

  <default>
    <joint type="slide" damping="0.2" frictionloss="0.05" armature="0" limited="false"/>
    <general dyntype="filter" dynprm="0.01" gaintype="fixed" gainprm="1" biastype="none"
             gear="1" ctrllimited="true" ctrlrange="-40 40" actearly="false"/>
  </default>

  <worldbody>
    <body name="robot" pos="0 0 0">
      <joint name="x" axis="1 0 0"/>
      <joint name="y" axis="0 1 0"/>
      <inertial pos="0 0 0" mass="1.25" diaginertia="0.01 0.01 0.01"/>
      <geom name="chassis" type="box" size="0.1 0.1 0.05" contype="0" conaffinity="0"/>
    </body>
  </worldbody>

  <actuator>
    <general name="fx" joint="x"/>
    <general name="fy" joint="y"/>
  </actuator>
</mujoco>
