<!--
  NAO-like small humanoid (about 5.3 kg) for the hands-and-knees crawl of
  Li, Lowe & Ziemke 2014, section 3.1. Written for cpgjax from the published NAO H25
  kinematics and masses (docs/design.md §4); primitive geoms only, so that MJX can step it.

  Frames: the torso frame is NAO's: x forward (chest), y left, z up along the spine
  (hips -> shoulders); the torso origin is NAO's torso origin (hips 0.085 below, shoulders
  0.100 above). Every link is in its zero pose as NAO's: arms point forward (+x), legs down.
  Joint signs follow NAO: ShoulderPitch + moves the arm down, LShoulderRoll + moves the left
  arm out, LElbowRoll - bends the elbow, LHipRoll + moves the left leg out, HipPitch - flexes
  the hip (thigh forward), KneePitch + bends the knee, AnklePitch + points the toes down.
  Right-side roll joints are mirrored (their ranges are the left ranges negated).

  Joints (14 hinges + the torso's free joint, 20 dof):
    actuated by the crawl controller: L/R ShoulderPitch, ShoulderRoll, HipPitch, HipRoll
      (8 CPG-clocked joints) and L/R ElbowRoll (followers of the shoulder pitch);
    held: L/R KneePitch and AnklePitch keep their joints and have position actuators of the
      same servo type, held at the keyframe ctrl (they carry load and a user may want to move
      them later).
    removed (welded at a fixed angle, baked into the child body frame): HeadYaw, HeadPitch,
      HipYawPitch (0), ElbowYaw (L -90 deg, R +90 deg, so that the elbow roll bends the arm in
      the sagittal plane with the hand moving forward, as an infant's elbow does), WristYaw,
      AnkleRoll and the hand grippers. Removing them rather than holding them with stiff
      actuators saves 10 dof and 12 actuators in MJX and removes the stiffest (lightest) links, which
      would otherwise set the stable timestep.
  Masses (kg): torso 1.05 (+0.07 + 0.07 welded hip yaw-pitch links), head + neck 0.66,
  per arm: shoulder 0.093, upper arm + elbow 0.158 + 0.065, lower arm 0.078, hand 0.185;
  per leg: hip 0.14, thigh 0.39, tibia 0.301, ankle + foot 0.134 + 0.172. Total 5.28.

  Actuators: NAO's position servos, kp = 21 N m/rad, kv = 0.2 N m s/rad, force +-5 N m
  (a public MuJoCo NAO uses kp 21, +-5 N m). +-5 N m holds the crawl posture: the arms and
  thighs are close to vertical there, so the static loads are small (largest |torque| at the
  keyframe is printed by `cpgjax robot check nao`). ctrlrange = joint range (inheritrange).
  Armature 0.005 kg m^2 on every hinge: the reflected rotor inertia of NAO's high-ratio
  gearboxes (about 2e-7 kg m^2 x 150^2); it also keeps the light links stable at 5 ms.

  Contacts: only the floor touches the robot. Robot geoms that may touch the floor (hands,
  forearms, shins/knees, feet, torso, head) have contype=0 conaffinity=1; the floor has
  contype=1 conaffinity=0, so robot-robot pairs never pass the filter (no self-collision);
  all other robot geoms have contype=conaffinity=0. 10 floor pairs (23 MJX contacts).

  Numerics: timestep 5 ms (contact solref time constant 20 ms >= 2 timesteps; NAO's own
  servo loop runs at 10 ms, the spec's control_dt, so 2 physics substeps per control step).
  Newton solver with iterations=6, ls_iterations=8: in the unlearned crawl the solver needs
  1.9 iterations on average and never more than 5 (measured with the cap at 100); MJX's
  solver loop stops at convergence, so the cap only bounds its worst case. Euler integrator
  with eulerdamp disabled: with eulerdamp on, every Euler step factorises M + h*D a second
  time (a second dense Cholesky per step in MJX); the damping here (0.1 joint + 0.2
  actuator, against at least 0.005 armature) is small enough to integrate explicitly
  (h*d/I <= 0.3 << 2), so the implicit treatment buys nothing.

  Keyframe `crawl`: hands and knees, torso pitched forward, at rest. Built by holding the
  targets in `ctrl` (shoulder pitch 0.65, elbow roll -+0.38, hip pitch -0.6, knee 1.9, ankle
  0.9, rolls 0), ramped in over 2 s from the previous (hip pitch -1.08) keyframe, until at
  rest (|qvel| < 2e-5, the settling that `cpgjax robot fit` now does); `qpos` is that rest state, so the keyframe
  holds without moving. Spine-line angle (torso z vs the world vertical) 1.029 rad at rest;
  the unlearned crawl lifts it to a mean of 1.056 rad, between the paper's posture targets
  1.03 and 1.08 (see robots/nao/robot.toml). Under gravity the servos sit up to 0.018 rad from
  their targets: kp 21 against up to 0.37 N m of load.
-->
<mujoco model="nao">
  <compiler angle="radian" autolimits="true" inertiafromgeom="true"/>
  <option timestep="0.005" iterations="6" ls_iterations="8" integrator="Euler" solver="Newton"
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
    <material name="shell" rgba="0.93 0.93 0.95 1"/>
    <material name="joint" rgba="0.35 0.38 0.45 1"/>
    <material name="accent" rgba="0.15 0.45 0.85 1"/>
  </asset>

  <default>
    <joint type="hinge" armature="0.005" damping="0.1" limited="true"/>
    <geom contype="0" conaffinity="0" material="shell" friction="0.9 0.005 0.0001"/>
    <position kp="21" kv="0.2" forcerange="-5 5" inheritrange="1"/>
    <default class="touch">
      <!-- may touch the floor -->
      <geom contype="0" conaffinity="1"/>
    </default>
  </default>

  <worldbody>
    <!-- trackcom: the sun follows the robot, so its shadow stays in the shadow map -->
    <light name="sun" mode="trackcom" directional="true" pos="0 0 3" dir="-0.3 0.4 -1"
           diffuse="0.6 0.6 0.6"
           castshadow="true"/>
    <geom name="floor" type="plane" size="0 0 0.05" material="floor" contype="1"
          conaffinity="0" friction="0.9 0.005 0.0001"/>

    <body name="torso" pos="0 0 0.35">
      <freejoint name="root"/>
      <camera name="track" mode="track" pos="0.4 -0.8 0.2" xyaxes="0.912 0.410 0 -0.112 0.250 0.962"/>
      <geom name="chest" class="touch" type="box" size="0.045 0.06 0.075" pos="0 0 0.02"
            mass="0.85"/>
      <geom name="pelvis" type="capsule" fromto="0 -0.045 -0.07 0 0.045 -0.07" size="0.03"
            mass="0.2"/>
      <!-- HipYawPitch links, welded at 0 -->
      <geom name="LHipYawPitch_link" type="sphere" size="0.022" pos="0 0.05 -0.085"
            mass="0.07" material="joint"/>
      <geom name="RHipYawPitch_link" type="sphere" size="0.022" pos="0 -0.05 -0.085"
            mass="0.07" material="joint"/>

      <!-- head: HeadYaw and HeadPitch welded at 0 -->
      <body name="head" pos="0 0 0.1265">
        <geom name="neck" type="capsule" fromto="0 0 -0.02 0 0 0.02" size="0.02" mass="0.06"
              material="joint"/>
        <geom name="head" class="touch" type="sphere" size="0.058" pos="0 0 0.06" mass="0.6"/>
        <geom name="eyes" type="box" size="0.004 0.04 0.012" pos="0.055 0 0.065" mass="0.001"
              material="accent"/>
      </body>

      <!-- left arm -->
      <body name="LShoulder" pos="0 0.098 0.1">
        <joint name="LShoulderPitch" axis="0 1 0" range="-2.0857 2.0857"/>
        <geom name="LShoulder" type="sphere" size="0.026" mass="0.093" material="joint"/>
        <body name="LBicep">
          <joint name="LShoulderRoll" axis="0 0 1" range="-0.3142 1.3265"/>
          <geom name="LUpperArm" type="capsule" fromto="0.02 0 0 0.1 0.015 0" size="0.025"
                mass="0.223"/>
          <!-- ElbowYaw welded at -pi/2: elbow roll axis becomes +y -->
          <body name="LForeArm" pos="0.105 0.015 0" quat="0.7071068 -0.7071068 0 0">
            <joint name="LElbowRoll" axis="0 0 1" range="-1.5446 -0.0349"/>
            <geom name="LForeArm" class="touch" type="capsule" fromto="0 0 0 0.05 0 0"
                  size="0.022" mass="0.078"/>
            <geom name="LHand" class="touch" type="sphere" size="0.028" pos="0.088 0 0"
                  mass="0.185" material="joint"/>
          </body>
        </body>
      </body>

      <!-- right arm (mirror of the left) -->
      <body name="RShoulder" pos="0 -0.098 0.1">
        <joint name="RShoulderPitch" axis="0 1 0" range="-2.0857 2.0857"/>
        <geom name="RShoulder" type="sphere" size="0.026" mass="0.093" material="joint"/>
        <body name="RBicep">
          <joint name="RShoulderRoll" axis="0 0 1" range="-1.3265 0.3142"/>
          <geom name="RUpperArm" type="capsule" fromto="0.02 0 0 0.1 -0.015 0" size="0.025"
                mass="0.223"/>
          <!-- ElbowYaw welded at +pi/2: elbow roll axis becomes -y -->
          <body name="RForeArm" pos="0.105 -0.015 0" quat="0.7071068 0.7071068 0 0">
            <joint name="RElbowRoll" axis="0 0 1" range="0.0349 1.5446"/>
            <geom name="RForeArm" class="touch" type="capsule" fromto="0 0 0 0.05 0 0"
                  size="0.022" mass="0.078"/>
            <geom name="RHand" class="touch" type="sphere" size="0.028" pos="0.088 0 0"
                  mass="0.185" material="joint"/>
          </body>
        </body>
      </body>

      <!-- left leg (HipYawPitch welded at 0) -->
      <body name="LHip" pos="0 0.05 -0.085">
        <joint name="LHipRoll" axis="1 0 0" range="-0.3794 0.7905"/>
        <geom name="LHip" type="sphere" size="0.028" mass="0.14" material="joint"/>
        <body name="LThigh">
          <joint name="LHipPitch" axis="0 1 0" range="-1.5359 0.4840"/>
          <geom name="LThigh" type="capsule" fromto="0 0 -0.01 0 0 -0.085" size="0.034"
                mass="0.39"/>
          <body name="LTibia" pos="0 0 -0.1">
            <joint name="LKneePitch" axis="0 1 0" range="-0.0923 2.1125"/>
            <geom name="LShin" class="touch" type="capsule" fromto="0 0 0 0 0 -0.09"
                  size="0.03" mass="0.301"/>
            <!-- AnkleRoll welded at 0 -->
            <body name="LFoot" pos="0 0 -0.1029">
              <joint name="LAnklePitch" axis="0 1 0" range="-1.1894 0.9226"/>
              <geom name="LAnkle" type="sphere" size="0.02" mass="0.134" material="joint"/>
              <geom name="LFoot" class="touch" type="box" size="0.08 0.045 0.012"
                    pos="0.025 0 -0.0332" mass="0.172"/>
            </body>
          </body>
        </body>
      </body>

      <!-- right leg (mirror of the left) -->
      <body name="RHip" pos="0 -0.05 -0.085">
        <joint name="RHipRoll" axis="1 0 0" range="-0.7905 0.3794"/>
        <geom name="RHip" type="sphere" size="0.028" mass="0.14" material="joint"/>
        <body name="RThigh">
          <joint name="RHipPitch" axis="0 1 0" range="-1.5359 0.4840"/>
          <geom name="RThigh" type="capsule" fromto="0 0 -0.01 0 0 -0.085" size="0.034"
                mass="0.39"/>
          <body name="RTibia" pos="0 0 -0.1">
            <joint name="RKneePitch" axis="0 1 0" range="-0.0923 2.1125"/>
            <geom name="RShin" class="touch" type="capsule" fromto="0 0 0 0 0 -0.09"
                  size="0.03" mass="0.301"/>
            <body name="RFoot" pos="0 0 -0.1029">
              <joint name="RAnklePitch" axis="0 1 0" range="-1.1894 0.9226"/>
              <geom name="RAnkle" type="sphere" size="0.02" mass="0.134" material="joint"/>
              <geom name="RFoot" class="touch" type="box" size="0.08 0.045 0.012"
                    pos="0.025 0 -0.0332" mass="0.172"/>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <position name="LShoulderPitch" joint="LShoulderPitch"/>
    <position name="RShoulderPitch" joint="RShoulderPitch"/>
    <position name="LShoulderRoll" joint="LShoulderRoll"/>
    <position name="RShoulderRoll" joint="RShoulderRoll"/>
    <position name="LHipPitch" joint="LHipPitch"/>
    <position name="RHipPitch" joint="RHipPitch"/>
    <position name="LHipRoll" joint="LHipRoll"/>
    <position name="RHipRoll" joint="RHipRoll"/>
    <position name="LElbowRoll" joint="LElbowRoll"/>
    <position name="RElbowRoll" joint="RElbowRoll"/>
    <!-- held at the keyframe ctrl -->
    <position name="LKneePitch" joint="LKneePitch"/>
    <position name="RKneePitch" joint="RKneePitch"/>
    <position name="LAnklePitch" joint="LAnklePitch"/>
    <position name="RAnklePitch" joint="RAnklePitch"/>
  </actuator>

  <keyframe>
    <key name="crawl"
         qpos="0 0 0.164654 0.870531 -3.16729e-17 0.492113 -1.81419e-16 0.642672 0.00583785 -0.391092 0.642672 -0.00583785 0.391092 -3.56152e-16 -0.603973 1.88258 0.898167 -3.56951e-16 -0.603973 1.88258 0.898167"
         ctrl="0.65 0.65 0 0 -0.6 -0.6 0 0 -0.38 0.38 1.9 1.9 0.9 0.9"/>
  </keyframe>
</mujoco>
