<!-- Patient arm: a planar shoulder-elbow arm (upper arm, forearm + hand) with six muscle actuators on
     fixed-moment-arm tendons.  Every number is sourced in README.md ([W] Winter 2009, [A26] the
     OpenSim Arm26 values as shipped in myo-sim 0.2.3, [AAOS] joint ranges, [M13] MuJoCo's muscle
     model, [S] assumption).  The arm moves in the horizontal plane of the robot's handle (vertical
     joint axes).  twin.config.PatientConfig attaches the body `shoulder_base` (prefix `arm_`: `arm_shoulder_base`, joints `arm_shoulder`, `arm_elbow`, muscles `arm_sf` ...) to the coupled scene
     (placing it, rotating it so that its local +x points from the shoulder toward the robot) and
     ties the site `arm_hand` to the robot's handle; this file alone is a valid model (tests). -->
<mujoco model="patient arm">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.0005" integrator="implicitfast"/>

  <default>
    <default class="arm">
      <joint type="hinge" axis="0 0 1"/>
      <geom contype="0" conaffinity="0" group="2" density="0" rgba="0.93 0.78 0.66 1"/>
      <site size="0.008" group="4" rgba="0.2 0.8 0.3 1"/>
      <!-- [M13] muscle: activation 10 ms / deactivation 40 ms; operating range 0.75-1.05 L0 over
           the joint range; lmin/lmax/vmax/fvmax [M13] defaults except vmax 10 L0/s [Z89];
           fpmax 1e-6 (MuJoCo needs > 0; negligible): the passive tissue is the joints' stiffness/damping below (one closed form). -->
      <muscle ctrlrange="0 1" timeconst="0.01 0.04" range="0.75 1.05" lmin="0.5" lmax="1.6"
              vmax="10" fpmax="1e-6" fvmax="1.2"/>
    </default>
  </default>

  <worldbody>
    <body name="shoulder_base" childclass="arm">
      <geom name="torso_visual" type="box" size="0.1 0.18 0.02" pos="-0.12 0.14 0" rgba="0.3 0.45 0.6 0.5"/>
      <body name="upper">
        <!-- [W] upper arm of a 68 kg, 1.67 m adult: m = 0.028 M = 1.904 kg, L = 0.186 H = 0.31 m,
             CoM 0.436 L = 0.1352 m from the shoulder, I_cm = m (0.322 L)^2 = 0.01897 kg m2 -->
        <inertial pos="0.1352 0 0" mass="1.904" diaginertia="0.0015 0.01897 0.01897"/>
        <!-- [AAOS] horizontal extension 45 deg behind the frontal plane, horizontal flexion 135 deg
             from it (0 = arm pointing forward, toward the robot); [S] passive stiffness/damping;
             springref: the rest posture holding the handle at the robot's home (README) -->
        <joint name="shoulder" range="-2.356194 0.785398" stiffness="2.0" damping="0.2"
               springref="-0.8308"/>
        <geom name="upper_visual" type="capsule" fromto="0 0 0 0.31 0 0" size="0.045"/>
        <body name="forearm" pos="0.31 0 0">
          <!-- [W] forearm + hand: m = 0.022 M = 1.496 kg, reference length (elbow - ulnar styloid)
               0.146 H = 0.244 m, CoM 0.682 of it = 0.1664 m, I_cm = m (0.468 x 0.244)^2 =
               0.01951 kg m2; the grip (hand centre) at l2 = 0.34 m -->
          <inertial pos="0.1664 0 0" mass="1.496" diaginertia="0.0008 0.01951 0.01951"/>
          <!-- [AAOS] elbow flexion 0-150 deg -->
          <joint name="elbow" range="0 2.617994" stiffness="1.5" damping="0.15"
                 springref="1.5708"/>
          <geom name="forearm_visual" type="capsule" fromto="0 0 0 0.3 0 0" size="0.035"/>
          <geom name="hand_visual" type="ellipsoid" size="0.05 0.035 0.02" pos="0.32 0 0"/>
          <site name="hand" pos="0.34 0 0"/>
        </body>
      </body>
    </body>
  </worldbody>

  <tendon>
    <!-- fixed moment arms [S] in the 0.02-0.05 m range of planar six-muscle arm models:
         length = -r q for a flexor (it shortens as the joint flexes), +r q for an extensor, so
         the muscle's pulling force -F gives the joint torque +F r (flexor) / -F r (extensor) -->
    <fixed name="sf_tendon"><joint joint="shoulder" coef="-0.04"/></fixed>
    <fixed name="se_tendon"><joint joint="shoulder" coef="0.04"/></fixed>
    <fixed name="ef_tendon"><joint joint="elbow" coef="-0.03"/></fixed>
    <fixed name="ee_tendon"><joint joint="elbow" coef="0.03"/></fixed>
    <fixed name="bf_tendon">
      <joint joint="shoulder" coef="-0.03"/><joint joint="elbow" coef="-0.03"/>
    </fixed>
    <fixed name="be_tendon">
      <joint joint="shoulder" coef="0.03"/><joint joint="elbow" coef="0.03"/>
    </fixed>
  </tendon>

  <actuator>
    <!-- peak isometric forces: [S] shoulder mono-articular pair; [A26] elbow flexor = BRA (976 N),
         elbow extensor = TRIlat + TRImed (1209 N), bi-articular flexor = BIClong + BICshort
         (1031 N), bi-articular extensor = TRIlong (770 N).  lengthrange = the tendon length over
         the joint ranges (fixed tendons: exact, no compiler search). -->
    <muscle name="sf" class="arm" tendon="sf_tendon" force="800" lengthrange="-0.0314159 0.0942478"/>
    <muscle name="se" class="arm" tendon="se_tendon" force="800" lengthrange="-0.0942478 0.0314159"/>
    <muscle name="ef" class="arm" tendon="ef_tendon" force="976" lengthrange="-0.0785398 0"/>
    <muscle name="ee" class="arm" tendon="ee_tendon" force="1209" lengthrange="0 0.0785398"/>
    <muscle name="bf" class="arm" tendon="bf_tendon" force="1031" lengthrange="-0.1021018 0.0706858"/>
    <muscle name="be" class="arm" tendon="be_tendon" force="770" lengthrange="-0.0706858 0.1021018"/>
  </actuator>
</mujoco>
