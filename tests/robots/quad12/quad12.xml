<!--
  A 12-DoF quadruped of commercial proportions, written as a user brings one: the layout of
  the public Unitree Go1 model (trunk 0.38 x 0.19 x 0.11 m, 12.3 kg; hips at +-0.188 / +-0.047,
  thighs and calves 0.213 m; abduction, hip and knee position servos kp 100; sphere feet) with
  the visual meshes left out. Nothing here is tuned for cpgjax: every geom keeps MuJoCo's
  default collision bitmask (contype = conaffinity = 1), so the links' capsules may collide
  with one another, and the "home" keyframe holds the feet about 1 cm above the floor. Only
  the tests use it (cpgjax robot new / fit / check on a model it has never seen).
-->
<mujoco model="quad12">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" cone="elliptic" impratio="10"/>

  <default>
    <default class="quad">
      <geom friction="0.8" condim="3"/>
      <joint axis="0 1 0" damping="2" armature="0.01" frictionloss="0.2"/>
      <position kp="100" forcerange="-23.7 23.7"/>
      <default class="abduction">
        <joint axis="1 0 0" damping="1" range="-0.863 0.863"/>
        <position ctrlrange="-0.863 0.863"/>
      </default>
      <default class="hip">
        <joint range="-0.686 4.501"/>
        <position ctrlrange="-0.686 4.501"/>
      </default>
      <default class="knee">
        <joint range="-2.818 -0.888"/>
        <position forcerange="-35.55 35.55" ctrlrange="-2.818 -0.888"/>
      </default>
      <default class="thigh">
        <geom type="capsule" size="0.02" fromto="0 0 0 0 0 -0.2" mass="1.009" rgba="0.3 0.3 0.35 1"/>
      </default>
      <default class="calf">
        <geom type="capsule" size="0.012" fromto="0 0 0 0 0 -0.195" mass="0.19" rgba="0.2 0.2 0.2 1"/>
      </default>
      <default class="foot">
        <geom type="sphere" size="0.023" pos="0 0 -0.213" mass="0.006" rgba="0.1 0.1 0.1 1"/>
      </default>
    </default>
  </default>

  <asset>
    <texture name="grid" type="2d" builtin="checker" width="256" height="256" rgb1="0.6 0.65 0.7"
             rgb2="0.45 0.5 0.55"/>
    <material name="grid" texture="grid" texrepeat="10 10"/>
  </asset>

  <worldbody>
    <light pos="0 0 3" dir="0 0 -1" directional="true"/>
    <geom name="ground" type="plane" size="0 0 0.05" material="grid"/>
    <body name="trunk" pos="0 0 0.30" childclass="quad">
      <freejoint/>
      <geom name="trunk" type="box" size="0.19 0.047 0.057" mass="5.2" rgba="0.75 0.75 0.78 1"/>
      <geom name="trunk_l" type="cylinder" size="0.05 0.16" quat="1 0 1 0" pos="0 0.045 0" mass="0.5"/>
      <geom name="trunk_r" type="cylinder" size="0.05 0.16" quat="1 0 1 0" pos="0 -0.045 0" mass="0.5"/>
      <body name="FR_hip" pos="0.1881 -0.04675 0">
        <joint class="abduction" name="FR_hip_joint"/>
        <geom type="cylinder" size="0.046 0.02" pos="0 -0.045 0" quat="1 1 0 0" mass="0.68"/>
        <body name="FR_thigh" pos="0 -0.08 0">
          <joint class="hip" name="FR_thigh_joint"/>
          <geom class="thigh"/>
          <body name="FR_calf" pos="0 0 -0.213">
            <joint class="knee" name="FR_calf_joint"/>
            <geom class="calf"/>
            <geom name="FR" class="foot"/>
          </body>
        </body>
      </body>
      <body name="FL_hip" pos="0.1881 0.04675 0">
        <joint class="abduction" name="FL_hip_joint"/>
        <geom type="cylinder" size="0.046 0.02" pos="0 0.045 0" quat="1 1 0 0" mass="0.68"/>
        <body name="FL_thigh" pos="0 0.08 0">
          <joint class="hip" name="FL_thigh_joint"/>
          <geom class="thigh"/>
          <body name="FL_calf" pos="0 0 -0.213">
            <joint class="knee" name="FL_calf_joint"/>
            <geom class="calf"/>
            <geom name="FL" class="foot"/>
          </body>
        </body>
      </body>
      <body name="RR_hip" pos="-0.1881 -0.04675 0">
        <joint class="abduction" name="RR_hip_joint"/>
        <geom type="cylinder" size="0.046 0.02" pos="0 -0.045 0" quat="1 1 0 0" mass="0.68"/>
        <body name="RR_thigh" pos="0 -0.08 0">
          <joint class="hip" name="RR_thigh_joint"/>
          <geom class="thigh"/>
          <body name="RR_calf" pos="0 0 -0.213">
            <joint class="knee" name="RR_calf_joint"/>
            <geom class="calf"/>
            <geom name="RR" class="foot"/>
          </body>
        </body>
      </body>
      <body name="RL_hip" pos="-0.1881 0.04675 0">
        <joint class="abduction" name="RL_hip_joint"/>
        <geom type="cylinder" size="0.046 0.02" pos="0 0.045 0" quat="1 1 0 0" mass="0.68"/>
        <body name="RL_thigh" pos="0 0.08 0">
          <joint class="hip" name="RL_thigh_joint"/>
          <geom class="thigh"/>
          <body name="RL_calf" pos="0 0 -0.213">
            <joint class="knee" name="RL_calf_joint"/>
            <geom class="calf"/>
            <geom name="RL" class="foot"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <position class="abduction" name="FR_hip" joint="FR_hip_joint"/>
    <position class="hip" name="FR_thigh" joint="FR_thigh_joint"/>
    <position class="knee" name="FR_calf" joint="FR_calf_joint"/>
    <position class="abduction" name="FL_hip" joint="FL_hip_joint"/>
    <position class="hip" name="FL_thigh" joint="FL_thigh_joint"/>
    <position class="knee" name="FL_calf" joint="FL_calf_joint"/>
    <position class="abduction" name="RR_hip" joint="RR_hip_joint"/>
    <position class="hip" name="RR_thigh" joint="RR_thigh_joint"/>
    <position class="knee" name="RR_calf" joint="RR_calf_joint"/>
    <position class="abduction" name="RL_hip" joint="RL_hip_joint"/>
    <position class="hip" name="RL_thigh" joint="RL_thigh_joint"/>
    <position class="knee" name="RL_calf" joint="RL_calf_joint"/>
  </actuator>

  <keyframe>
    <key name="home" qpos="0 0 0.30 1 0 0 0 0 0.9 -1.8 0 0.9 -1.8 0 0.9 -1.8 0 0.9 -1.8"
         ctrl="0 0.9 -1.8 0 0.9 -1.8 0 0.9 -1.8 0 0.9 -1.8"/>
  </keyframe>
</mujoco>
