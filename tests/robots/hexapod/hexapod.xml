<!--
  A six-legged walker (2 kg), written as a user brings one: per leg a swing hip (vertical
  axis: fore and aft) and a lift hip (along the body: up and down) on position servos, and a
  rigid femur-tibia ending in a sphere foot. Every geom keeps MuJoCo's default collision
  bitmask. Only the tests use it (six legs on the tripod, ripple and wave gaits).
-->
<mujoco model="hexapod">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002"/>
  <default>
    <geom friction="1.0" rgba="0.35 0.45 0.6 1"/>
    <joint damping="0.05" armature="0.002"/>
    <default class="swing">
      <joint axis="0 0 1" range="-0.8 0.8"/>
      <position kp="8" kv="0.15" ctrlrange="-0.8 0.8" forcerange="-3 3"/>
    </default>
    <default class="lift">
      <joint axis="1 0 0" range="-0.8 0.8"/>
      <position kp="8" kv="0.15" ctrlrange="-0.8 0.8" forcerange="-3 3"/>
    </default>
  </default>
  <worldbody>
    <light pos="0 0 3" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="0 0 0.05" rgba="0.8 0.8 0.8 1"/>
    <body name="thorax" pos="0 0 0.11">
      <freejoint/>
      <geom name="thorax" type="box" size="0.17 0.05 0.02" mass="1.2"/>
      <body name="coxa_lf" pos="0.12 0.060 0">
        <joint name="swing_lf" class="swing"/>
        <geom type="cylinder" size="0.018 0.012" mass="0.03" rgba="0.9 0.6 0.1 1"/>
        <body name="femur_lf">
          <joint name="lift_lf" class="lift"/>
          <geom name="femur_lf" type="capsule" size="0.012" fromto="0 0 0 0 0.080 0" mass="0.08"/>
          <geom name="tibia_lf" type="capsule" size="0.01" fromto="0 0.080 0 0 0.100 -0.09" mass="0.05"/>
          <geom name="foot_lf" type="sphere" size="0.013" pos="0 0.100 -0.09" mass="0.01" rgba="0.2 0.2 0.2 1"/>
        </body>
      </body>
      <body name="coxa_rf" pos="0.12 -0.060 0">
        <joint name="swing_rf" class="swing"/>
        <geom type="cylinder" size="0.018 0.012" mass="0.03" rgba="0.9 0.6 0.1 1"/>
        <body name="femur_rf">
          <joint name="lift_rf" class="lift"/>
          <geom name="femur_rf" type="capsule" size="0.012" fromto="0 0 0 0 -0.080 0" mass="0.08"/>
          <geom name="tibia_rf" type="capsule" size="0.01" fromto="0 -0.080 0 0 -0.100 -0.09" mass="0.05"/>
          <geom name="foot_rf" type="sphere" size="0.013" pos="0 -0.100 -0.09" mass="0.01" rgba="0.2 0.2 0.2 1"/>
        </body>
      </body>
      <body name="coxa_lm" pos="0.0 0.060 0">
        <joint name="swing_lm" class="swing"/>
        <geom type="cylinder" size="0.018 0.012" mass="0.03" rgba="0.9 0.6 0.1 1"/>
        <body name="femur_lm">
          <joint name="lift_lm" class="lift"/>
          <geom name="femur_lm" type="capsule" size="0.012" fromto="0 0 0 0 0.080 0" mass="0.08"/>
          <geom name="tibia_lm" type="capsule" size="0.01" fromto="0 0.080 0 0 0.100 -0.09" mass="0.05"/>
          <geom name="foot_lm" type="sphere" size="0.013" pos="0 0.100 -0.09" mass="0.01" rgba="0.2 0.2 0.2 1"/>
        </body>
      </body>
      <body name="coxa_rm" pos="0.0 -0.060 0">
        <joint name="swing_rm" class="swing"/>
        <geom type="cylinder" size="0.018 0.012" mass="0.03" rgba="0.9 0.6 0.1 1"/>
        <body name="femur_rm">
          <joint name="lift_rm" class="lift"/>
          <geom name="femur_rm" type="capsule" size="0.012" fromto="0 0 0 0 -0.080 0" mass="0.08"/>
          <geom name="tibia_rm" type="capsule" size="0.01" fromto="0 -0.080 0 0 -0.100 -0.09" mass="0.05"/>
          <geom name="foot_rm" type="sphere" size="0.013" pos="0 -0.100 -0.09" mass="0.01" rgba="0.2 0.2 0.2 1"/>
        </body>
      </body>
      <body name="coxa_lr" pos="-0.12 0.060 0">
        <joint name="swing_lr" class="swing"/>
        <geom type="cylinder" size="0.018 0.012" mass="0.03" rgba="0.9 0.6 0.1 1"/>
        <body name="femur_lr">
          <joint name="lift_lr" class="lift"/>
          <geom name="femur_lr" type="capsule" size="0.012" fromto="0 0 0 0 0.080 0" mass="0.08"/>
          <geom name="tibia_lr" type="capsule" size="0.01" fromto="0 0.080 0 0 0.100 -0.09" mass="0.05"/>
          <geom name="foot_lr" type="sphere" size="0.013" pos="0 0.100 -0.09" mass="0.01" rgba="0.2 0.2 0.2 1"/>
        </body>
      </body>
      <body name="coxa_rr" pos="-0.12 -0.060 0">
        <joint name="swing_rr" class="swing"/>
        <geom type="cylinder" size="0.018 0.012" mass="0.03" rgba="0.9 0.6 0.1 1"/>
        <body name="femur_rr">
          <joint name="lift_rr" class="lift"/>
          <geom name="femur_rr" type="capsule" size="0.012" fromto="0 0 0 0 -0.080 0" mass="0.08"/>
          <geom name="tibia_rr" type="capsule" size="0.01" fromto="0 -0.080 0 0 -0.100 -0.09" mass="0.05"/>
          <geom name="foot_rr" type="sphere" size="0.013" pos="0 -0.100 -0.09" mass="0.01" rgba="0.2 0.2 0.2 1"/>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <position name="swing_lf" joint="swing_lf" class="swing"/>
    <position name="lift_lf" joint="lift_lf" class="lift"/>
    <position name="swing_rf" joint="swing_rf" class="swing"/>
    <position name="lift_rf" joint="lift_rf" class="lift"/>
    <position name="swing_lm" joint="swing_lm" class="swing"/>
    <position name="lift_lm" joint="lift_lm" class="lift"/>
    <position name="swing_rm" joint="swing_rm" class="swing"/>
    <position name="lift_rm" joint="lift_rm" class="lift"/>
    <position name="swing_lr" joint="swing_lr" class="swing"/>
    <position name="lift_lr" joint="lift_lr" class="lift"/>
    <position name="swing_rr" joint="swing_rr" class="swing"/>
    <position name="lift_rr" joint="lift_rr" class="lift"/>
  </actuator>
  <keyframe>
    <key name="home" qpos="0 0 0.11 1 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0" ctrl="0 0 0 0 0 0 0 0 0 0 0 0"/>
  </keyframe>
</mujoco>
