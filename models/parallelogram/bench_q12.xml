<!-- Single-actuator bench for joint q12 (decoupled physics): one geared DC motor driving crank l2 plus
     a lumped disc on its axis (one inertial: crank + disc) that carries the rest of the inertia q12 sees in the coupled robot at
     zero payload, so the joint inertia equals the constant diagonal term d22 of the
     parallelogram's mass matrix (README.md, "Benches").
     d22 = 0.080897 kg.m2 = crank2 (0.00019125 + 0.15 0.06^2) + coupler (0.00340875 + 0.45 0.15^2)
     + handle (3.24e-5 + 0.2 0.3^2) + closing link 0.25 l2^2 + rotor 30^2 5e-5; the disc carries
     0.035166 (coupler, handle, closing link: 0.9 kg on the axis). -->
<mujoco model="parallelogram bench q12">
  <include file="common.xml"/>

  <statistic center="0 0 0" extent="0.4"/>
  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
  </visual>

  <asset>
    <material name="aluminium" rgba="0.72 0.74 0.78 1"/>
    <material name="dark" rgba="0.15 0.15 0.17 1"/>
    <material name="accent" rgba="0.15 0.45 0.8 1"/>
  </asset>

  <worldbody>
    <light name="top" pos="0 0 1.0" dir="0 0 -1"/>
    <geom name="floor" type="plane" size="0.5 0.5 0.05" pos="0 0 -0.16" rgba="0.2 0.3 0.4 1"/>
    <camera name="top" pos="0 0.1 0.9" xyaxes="1 0 0 0 1 0" fovy="45"/>
    <body name="base" childclass="parallelogram">
      <geom name="base_plate" class="visual" type="box" size="0.09 0.09 0.006" pos="0 0 -0.006" material="dark"/>
      <geom name="motor_q12_housing" class="visual" type="cylinder" size="0.026 0.07" pos="0 0 -0.082" material="dark"/>
      <body name="link2" pos="0 0 0.03">
        <!-- crank l2 (0.15 kg, 0.12 m, along +x at zero) + lumped disc on the axis (0.9 kg, Izz 0.035166) -->
        <inertial pos="0.00857142857 0 0" mass="1.05" diaginertia="0.01759605 0.0182276571 0.0358201071"/>
        <joint name="q12"/>
        <geom name="link2_visual" class="visual" type="box" size="0.06 0.015 0.006" pos="0.06 0 0" material="aluminium"/>
        <geom name="lumped_load_visual" class="visual" type="cylinder" size="0.05 0.004" pos="0 0 0.014" material="accent"/>
        <geom name="link2_hub" class="visual" type="cylinder" size="0.018 0.008" material="dark"/>
        <geom name="link2_collision" class="collision" type="box" size="0.06 0.015 0.006" pos="0.06 0 0"/>
        <site name="link2_tip" pos="0.12 0 0"/>
      </body>
    </body>
  </worldbody>

  <actuator>
    <dcmotor name="motor_q12" class="motor" joint="q12"/>
  </actuator>

  <sensor>
    <jointpos name="q12_pos" joint="q12"/>
    <jointvel name="q12_vel" joint="q12"/>
  </sensor>

  <keyframe>
    <key name="home" qpos="0"/>
  </keyframe>
</mujoco>
