<!--
  GhostDog: the EPFL BioRob puppy of Li, Lowe & Ziemke 2014, section 3.2 (double-suspension
  gallop), rewritten for cpgjax in MuJoCo z-up from the public Webots GhostDog description
  (docs/design.md §4); primitive geoms only, so that MJX can step it.

  Frames: x forward, y left, z up. Webots is y-up with the hinge axes along Webots +z, which
  is MuJoCo -y (the robot's right); so every hip and knee hinge here has axis 0 -1 0 and the
  Webots angles carry over with their signs: a positive hip angle swings the foot forward,
  a positive knee angle swings the tibia forward relative to the femur (the knees of all four
  legs bend the same way, apex backwards, as in the Webots model). The public controller's
  targets (front 0.5 sin(phi) + 0.1, rear 0.8 sin(phi + 2) - 0.2) therefore apply unchanged.

  Bodies and masses (kg):
    torso (front body, root, free joint): box 0.30 x 0.20 (width) x 0.10 (height), density
      700 (4.2 kg);
    head: neck links 0.075 + 0.06 and head box 0.16 x 0.16 x 0.10, 1.28 kg, in the Webots rest
      pose (neck0 at the front face, 45 deg up, neck1 vertical). Held by welding: the neck
      and head joints are removed (they are never driven in the paper's experiments), which
      saves 3 dof and 3 stiff actuators in MJX;
    pelvis (rear body): box 0.20 x 0.20 x 0.10, 4 kg, centre 0.13 behind the spine hinge;
      the spine hinge sits at x = -0.18 on the torso with a VERTICAL axis (Webots axis 0 1 0:
      the spine turns the robot, range +-0.6). Held stiff by a position actuator `spine`
      (kp 1000 N m/rad, kv 10, +-100 N m) at the keyframe ctrl 0: an actuator rather than a
      weld so that a spec can drive it (as a [[joints]] or [[followers]] entry) without
      editing this file;
    legs: hips at (0.08, +-0.12, 0) on the torso and (-0.16, +-0.12, 0) on the pelvis, pitch
      hinges, range +-pi/2; femur 0.14 m, 0.2 kg; knee: a passive hinge, rest bend 0.7 rad
      (springref), stiffness 25 N m/rad, damping 0.1 N m s/rad (the Webots knee motor that
      holds the 0.7 offset is folded into springref); tibia 0.14 m, 0.2 kg, its mass at the
      knee as in Webots (the tibia Solid has no centerOfMass, so its mass sits at its joint);
      foot: sphere r 0.04, 0.01 kg (the Webots foot is a cylinder r 0.04; a sphere is MJX's
      cheapest contact). Total 11.3 kg.

  Hip actuators: position servos with a first-order target filter (timeconst 0.15 s, MuJoCo
  dyntype filterexact: one activation per hip, set in the keyframe), kp = 45 N m/rad,
  kv = 5 N m s/rad, force +-100 N m (the Webots motors' maxTorque). Why: a Webots
  RotationalMotor in position mode is a velocity servo, joint velocity = P (target - angle)
  with the default P = 10 1/s, so the joint follows a first-order lag of its target (time
  constant 1/P = 0.1 s) and is heavily damped. A stiff, lightly damped MuJoCo servo
  (kp 100-300, kv 3) tracks the 1.7 Hz targets without that lag and makes the legs springy on
  landing: without the filter, 51 of the 54 settings tried (kp 30-300, kv 1-30, friction
  0.3-1, Euler and implicitfast) fell or flipped in the unlearned gait within 10 s, and none
  survived random learned weights. Over a grid of filter time constants 0.1-0.2 s, kp 30-60
  and kv 3-5, this setting was the most robust: the unlearned gait and 24 random weight sets
  of the learners' exploration size (sigma 0.1 and 0.2) ran 10 s without a fall at friction
  1.0 and 0.7 (max tilt 0.8 rad). The price: the filter (gain 0.53 at 1.7 Hz) and the soft
  kp under stance loads leave the hips swinging +-0.20 rad (front, target +-0.5) and
  +-0.19 rad (rear, target +-0.8) in the unlearned gait; learned DMP shapes can ask for more.
  Armature 0.01 kg m^2 on the hips (geared motor), 0.001 on the knees.

  Contacts: only the floor touches the robot (feet, knees, torso, pelvis and head):
  robot geoms that may touch have contype=0 conaffinity=1, the floor contype=1 conaffinity=0,
  so robot-robot pairs never pass the filter; all other robot geoms have 0/0. 11 floor pairs.
  Friction 1 (the Webots world's Coulomb friction; its force-dependent slip has no MuJoCo
  equivalent and is left out).

  Numerics: timestep 4 ms (the Webots world's basicTimeStep), so the public controller's
  16 ms control step is 4 substeps. Newton solver with iterations=6, ls_iterations=8: in the
  unlearned gallop the solver needs 1.3 iterations on average and never more than 5
  (measured with the cap at 100); MJX's solver loop stops at convergence, so the cap only
  bounds its worst case. Euler with eulerdamp disabled: eulerdamp would factorise M + h*D a
  second time every step (expensive in MJX) for joint damping that is small against the
  inertias here; explicit damping is stable when h*d/I < 2, and the largest here, hip
  actuator kv with armature, is 0.004 * 5 / 0.0155 = 1.3 (actuator kv is explicit under
  Euler anyway).
-->
<mujoco model="ghostdog">
  <compiler angle="radian" autolimits="true" inertiafromgeom="true"/>
  <option timestep="0.004" iterations="6" ls_iterations="8" integrator="Euler" solver="Newton"
          cone="pyramidal">
    <flag eulerdamp="disable"/>
  </option>

  <visual>
    <global offwidth="1280" offheight="960"/>
    <quality shadowsize="4096"/>
    <!-- Shadow frustum of the sun: shadowclip 1 (x extent) clipped the robot's shadow into
         speckles; at 3 the shadow is solid and the floor shows no self-shadowing acne. -->
    <map shadowclip="3"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.5 0.5 0.5" specular="0.1 0.1 0.1"/>
  </visual>

  <asset>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.55 0.7 0.88" rgb2="0.95 0.97 1"
             width="512" height="512"/>
    <texture name="grid" type="2d" builtin="checker" width="512" height="512"
             rgb1="0.55 0.62 0.70" rgb2="0.40 0.47 0.55"/>
    <material name="floor" texture="grid" texrepeat="20 20" reflectance="0.05"/>
    <material name="body" rgba="0.55 0.57 0.62 1"/>
    <material name="joint" rgba="1 0.7 0 1"/>
    <material name="foot" rgba="0.9 0.1 0.1 1"/>
  </asset>

  <default>
    <joint type="hinge" axis="0 -1 0" limited="true"/>
    <geom contype="0" conaffinity="0" material="body" friction="1 0.005 0.0001"/>
    <default class="touch">
      <geom contype="0" conaffinity="1"/>
    </default>
    <default class="hip">
      <joint range="-1.5708 1.5708" armature="0.01" damping="0.05"/>
      <position kp="45" kv="5" timeconst="0.15" forcerange="-100 100" inheritrange="1"/>
    </default>
    <default class="knee">
      <joint range="-0.3 2.4" springref="0.7" stiffness="25" damping="0.1" armature="0.001"/>
    </default>
  </default>

  <worldbody>
    <!-- trackcom: the sun follows the robot, so its shadow stays in the shadow map -->
    <light name="sun" mode="trackcom" directional="true" pos="0 0 3" dir="-0.3 0.4 -1"
           diffuse="0.6 0.6 0.6"
           castshadow="true"/>
    <geom name="floor" type="plane" size="0 0 0.05" material="floor" contype="1"
          conaffinity="0" friction="1 0.005 0.0001"/>

    <body name="torso" pos="0 0 0.3">
      <freejoint name="root"/>
      <camera name="track" mode="track" pos="0.6 -1.1 0.35" xyaxes="0.844 0.537 0 -0.157 0.247 0.956"/>
      <geom name="torso" class="touch" type="box" size="0.15 0.1 0.05" density="700"/>

      <!-- neck and head, welded in the Webots rest pose -->
      <body name="head" pos="0.15 0 0">
        <geom name="neck0" type="capsule" fromto="0 0 0 0.0707 0 0.0707" size="0.02"
              mass="0.075" material="joint"/>
        <geom name="neck1" type="capsule" fromto="0.0707 0 0.0707 0.0707 0 0.1507" size="0.02"
              mass="0.06" material="joint"/>
        <geom name="head" class="touch" type="box" size="0.08 0.08 0.05" pos="0.1207 0 0.1907"
              mass="1.28"/>
        <geom name="eye_l" type="sphere" size="0.02" pos="0.2 0.045 0.21" mass="0.001"
              material="foot"/>
        <geom name="eye_r" type="sphere" size="0.02" pos="0.2 -0.045 0.21" mass="0.001"
              material="foot"/>
      </body>

      <!-- front legs -->
      <body name="femur_fl" pos="0.08 0.12 0">
        <joint name="hip_fl" class="hip"/>
        <geom type="cylinder" size="0.03 0.02" zaxis="0 1 0" mass="0.001" material="joint"/>
        <geom name="femur_fl" type="capsule" fromto="0 0 -0.01 0 0 -0.13" size="0.02" mass="0.2"/>
        <body name="tibia_fl" pos="0 0 -0.14">
          <joint name="knee_fl" class="knee"/>
          <geom name="knee_fl" class="touch" type="sphere" size="0.028" mass="0.195"
                material="joint"/>
          <geom name="tibia_fl" type="capsule" fromto="0 0 0 0 0 -0.13" size="0.018" mass="0.005"/>
          <geom name="foot_fl" class="touch" type="sphere" size="0.04" pos="0 0 -0.14"
                mass="0.01" material="foot"/>
        </body>
      </body>
      <body name="femur_fr" pos="0.08 -0.12 0">
        <joint name="hip_fr" class="hip"/>
        <geom type="cylinder" size="0.03 0.02" zaxis="0 1 0" mass="0.001" material="joint"/>
        <geom name="femur_fr" type="capsule" fromto="0 0 -0.01 0 0 -0.13" size="0.02" mass="0.2"/>
        <body name="tibia_fr" pos="0 0 -0.14">
          <joint name="knee_fr" class="knee"/>
          <geom name="knee_fr" class="touch" type="sphere" size="0.028" mass="0.195"
                material="joint"/>
          <geom name="tibia_fr" type="capsule" fromto="0 0 0 0 0 -0.13" size="0.018" mass="0.005"/>
          <geom name="foot_fr" class="touch" type="sphere" size="0.04" pos="0 0 -0.14"
                mass="0.01" material="foot"/>
        </body>
      </body>

      <!-- rear body on the (vertical-axis) spine hinge -->
      <body name="pelvis" pos="-0.18 0 0">
        <joint name="spine" axis="0 0 1" range="-0.6 0.6" damping="0.5" armature="0.01"/>
        <geom type="cylinder" size="0.06 0.055" mass="0.001" material="joint"/>
        <geom name="pelvis" class="touch" type="box" size="0.1 0.1 0.05" pos="-0.13 0 0"
              mass="4"/>
        <body name="femur_rl" pos="-0.16 0.12 0">
          <joint name="hip_rl" class="hip"/>
          <geom type="cylinder" size="0.03 0.02" zaxis="0 1 0" mass="0.001" material="joint"/>
          <geom name="femur_rl" type="capsule" fromto="0 0 -0.01 0 0 -0.13" size="0.02"
                mass="0.2"/>
          <body name="tibia_rl" pos="0 0 -0.14">
            <joint name="knee_rl" class="knee"/>
            <geom name="knee_rl" class="touch" type="sphere" size="0.028" mass="0.195"
                material="joint"/>
            <geom name="tibia_rl" type="capsule" fromto="0 0 0 0 0 -0.13" size="0.018"
                  mass="0.005"/>
            <geom name="foot_rl" class="touch" type="sphere" size="0.04" pos="0 0 -0.14"
                  mass="0.01" material="foot"/>
          </body>
        </body>
        <body name="femur_rr" pos="-0.16 -0.12 0">
          <joint name="hip_rr" class="hip"/>
          <geom type="cylinder" size="0.03 0.02" zaxis="0 1 0" mass="0.001" material="joint"/>
          <geom name="femur_rr" type="capsule" fromto="0 0 -0.01 0 0 -0.13" size="0.02"
                mass="0.2"/>
          <body name="tibia_rr" pos="0 0 -0.14">
            <joint name="knee_rr" class="knee"/>
            <geom name="knee_rr" class="touch" type="sphere" size="0.028" mass="0.195"
                material="joint"/>
            <geom name="tibia_rr" type="capsule" fromto="0 0 0 0 0 -0.13" size="0.018"
                  mass="0.005"/>
            <geom name="foot_rr" class="touch" type="sphere" size="0.04" pos="0 0 -0.14"
                  mass="0.01" material="foot"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <position name="hip_fl" joint="hip_fl" class="hip"/>
    <position name="hip_fr" joint="hip_fr" class="hip"/>
    <position name="hip_rl" joint="hip_rl" class="hip"/>
    <position name="hip_rr" joint="hip_rr" class="hip"/>
    <!-- held stiff at ctrl 0 -->
    <position name="spine" joint="spine" kp="1000" kv="10" forcerange="-100 100"
              inheritrange="1"/>
  </actuator>

  <keyframe>
    <key name="stand"
         qpos="0 0 0.271968 0.999506 -5.53876e-18 0.0314349 1.74197e-19 0.157985 0.79529 0.157985 0.79529 2.04874e-18 -0.164116 0.801221 -0.164116 0.801221"
         ctrl="0.1 0.1 -0.2 -0.2 0"
         act="0.1 0.1 -0.2 -0.2"/>
  </keyframe>
</mujoco>
