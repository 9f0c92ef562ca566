<!-- Single-actuator bench for joint q1 (decoupled physics, like the article's hardware bench of §4.4):
     one geared DC motor driving crank l1 and a lumped disc on its axis that carries the rest of the
     inertia q1 sees in the coupled robot at zero payload, so the joint inertia equals the constant
     diagonal term d11 of the parallelogram's mass matrix (README.md, "Benches").
     d11 = 0.077704 kg.m2 = crank1 0.003352 + coupler 0.45 l1^2 + handle 0.2 l1^2 + closing link
     (0.000852 + 0.25 0.1^2) + rotor 30^2 5e-5; the disc carries 0.029352 (coupler, handle,
     closing link: 0.9 kg on the axis). -->
<mujoco model="parallelogram bench q1">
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
      <geom name="motor_q1_housing" class="visual" type="cylinder" size="0.026 0.07" pos="0 0 -0.082" material="accent"/>
      <body name="link1" pos="0 0 0.03">
        <!-- crank l1 (0.25 kg, 0.20 m) + lumped disc on the axis (0.9 kg, Izz 0.029352) -->
        <inertial pos="0 0.0217391304 0" mass="1.15" diaginertia="0.0174688547 0.01469775 0.0321606047"/>
        <joint name="q1"/>
        <geom name="link1_visual" class="visual" type="box" size="0.015 0.1 0.006" pos="0 0.1 0" material="aluminium"/>
        <geom name="lumped_load_visual" class="visual" type="cylinder" size="0.05 0.004" pos="0 0 0.014" material="accent"/>
        <geom name="link1_hub" class="visual" type="cylinder" size="0.018 0.008" material="dark"/>
        <geom name="link1_collision" class="collision" type="box" size="0.015 0.1 0.006" pos="0 0.1 0"/>
        <site name="link1_tip" pos="0 0.2 0"/>
      </body>
    </body>
  </worldbody>

  <actuator>
    <dcmotor name="motor_q1" class="motor" joint="q1"/>
  </actuator>

  <sensor>
    <jointpos name="q1_pos" joint="q1"/>
    <jointvel name="q1_vel" joint="q1"/>
  </sensor>

  <keyframe>
    <key name="home" qpos="0"/>
  </keyframe>
</mujoco>
