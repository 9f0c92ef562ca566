<!-- Shared options and default classes of the parallelogram robot and its single-actuator bench.
     Every number is derived in twin/constants.py (sources there; assumptions in README.md). -->
<mujoco>
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.0005" integrator="implicitfast"/>

  <default>
    <default class="parallelogram">
      <joint type="hinge" axis="0 0 1"/>
      <site size="0.006" group="4" rgba="0.9 0.2 0.2 1"/>
      <default class="visual">
        <geom contype="0" conaffinity="0" group="2" density="0"/>
      </default>
      <default class="collision">
        <!-- contype 0: links never collide with each other; conaffinity 1: they can touch a scene object -->
        <geom contype="0" conaffinity="1" group="3" density="0"/>
      </default>
      <default class="pin">
        <!-- passive bearing pins of the loop -->
        <joint damping="0.001"/>
      </default>
      <default class="motor">
        <!-- 24 V geared DC motor, parameters on the motor shaft (gear 30):
             R and K (/ 30) from twin/constants.py: 120 rpm no-load WITH gearbox friction, stall 19.27 N.m / 10.78 A,
             armature = rotor inertia, damping = gearbox viscous friction / 30^2,
             LuGre = gearbox Coulomb/static friction / 30 (stiffness, damping / 30^2, Stribeck x 30). -->
        <dcmotor gear="30" resistance="2.226728810843" motorconst="0.05960459205537 0.05960459205537"
                 inductance="0.0006 0" thermal="2.5 0 60 0.00393 25 25"
                 lugre="2.222222222222 0.005555555556 0.02 0.02666666666667 3"
                 armature="5e-05" damping="5.555555555556e-05" ctrlrange="-24 24"/>
      </default>
    </default>
  </default>

  <visual>
    <global offwidth="1280" offheight="720"/>
  </visual>
</mujoco>
