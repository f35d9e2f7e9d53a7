<!--
  A sprawling four-legged robot (a salamander-like walker, 3.5 kg), written as a user brings
  one: each leg has a yaw hip (vertical axis: swings the leg fore and aft), a lift hip (along
  the body: raises the leg) and a passive spring knee whose shin points down and out. The
  "stand" keyframe has the knees at their spring rest, so the robot sinks a couple of
  centimetres onto its knees when released: the keyframe is not at rest. Every geom keeps
  MuJoCo's default collision bitmask. Only the tests use it.
-->
<mujoco model="sprawler">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002"/>
  <default>
    <geom friction="1.0" rgba="0.4 0.6 0.3 1"/>
    <joint damping="0.05" armature="0.002"/>
    <default class="yaw">
      <joint axis="0 0 1" range="-0.9 0.9"/>
      <position kp="15" kv="0.3" ctrlrange="-0.9 0.9" forcerange="-6 6"/>
    </default>
    <default class="lift">
      <joint axis="1 0 0" range="-0.9 0.9"/>
      <position kp="15" kv="0.3" ctrlrange="-0.9 0.9" forcerange="-6 6"/>
    </default>
    <default class="knee">
      <joint axis="1 0 0" range="-1.2 1.2" stiffness="8.0" damping="0.08"/>
    </default>
  </default>
  <worldbody>
    <light pos="0 0 3" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="0 0 0.05" rgba="0.8 0.8 0.8 1"/>
    <body name="body" pos="0 0 0.104">
      <freejoint/>
      <geom name="body" type="box" size="0.2 0.06 0.025" mass="2.0"/>
      <geom name="head" type="sphere" size="0.045" pos="0.23 0 0.005" mass="0.3"/>
      <body name="yaw_fl" pos="0.15 0.070 0">
        <joint name="yaw_fl" class="yaw"/>
        <geom type="sphere" size="0.022" mass="0.05" rgba="0.9 0.6 0.1 1"/>
        <body name="upper_fl">
          <joint name="lift_fl" class="lift"/>
          <geom name="upper_fl" type="capsule" size="0.016" fromto="0 0 0 0 0.120 0" mass="0.25"/>
          <body name="shin_fl" pos="0 0.120 0" euler="0.5 0 0">
            <joint name="knee_fl" class="knee"/>
            <geom name="shin_fl" type="capsule" size="0.012" fromto="0 0 0 0 0 -0.1" mass="0.1"/>
            <geom name="foot_fl" type="sphere" size="0.016" pos="0 0 -0.1" mass="0.02" rgba="0.2 0.2 0.2 1"/>
          </body>
        </body>
      </body>
      <body name="yaw_fr" pos="0.15 -0.070 0">
        <joint name="yaw_fr" class="yaw"/>
        <geom type="sphere" size="0.022" mass="0.05" rgba="0.9 0.6 0.1 1"/>
        <body name="upper_fr">
          <joint name="lift_fr" class="lift"/>
          <geom name="upper_fr" type="capsule" size="0.016" fromto="0 0 0 0 -0.120 0" mass="0.25"/>
          <body name="shin_fr" pos="0 -0.120 0" euler="-0.5 0 0">
            <joint name="knee_fr" class="knee"/>
            <geom name="shin_fr" type="capsule" size="0.012" fromto="0 0 0 0 0 -0.1" mass="0.1"/>
            <geom name="foot_fr" type="sphere" size="0.016" pos="0 0 -0.1" mass="0.02" rgba="0.2 0.2 0.2 1"/>
          </body>
        </body>
      </body>
      <body name="yaw_rl" pos="-0.15 0.070 0">
        <joint name="yaw_rl" class="yaw"/>
        <geom type="sphere" size="0.022" mass="0.05" rgba="0.9 0.6 0.1 1"/>
        <body name="upper_rl">
          <joint name="lift_rl" class="lift"/>
          <geom name="upper_rl" type="capsule" size="0.016" fromto="0 0 0 0 0.120 0" mass="0.25"/>
          <body name="shin_rl" pos="0 0.120 0" euler="0.5 0 0">
            <joint name="knee_rl" class="knee"/>
            <geom name="shin_rl" type="capsule" size="0.012" fromto="0 0 0 0 0 -0.1" mass="0.1"/>
            <geom name="foot_rl" type="sphere" size="0.016" pos="0 0 -0.1" mass="0.02" rgba="0.2 0.2 0.2 1"/>
          </body>
        </body>
      </body>
      <body name="yaw_rr" pos="-0.15 -0.070 0">
        <joint name="yaw_rr" class="yaw"/>
        <geom type="sphere" size="0.022" mass="0.05" rgba="0.9 0.6 0.1 1"/>
        <body name="upper_rr">
          <joint name="lift_rr" class="lift"/>
          <geom name="upper_rr" type="capsule" size="0.016" fromto="0 0 0 0 -0.120 0" mass="0.25"/>
          <body name="shin_rr" pos="0 -0.120 0" euler="-0.5 0 0">
            <joint name="knee_rr" class="knee"/>
            <geom name="shin_rr" type="capsule" size="0.012" fromto="0 0 0 0 0 -0.1" mass="0.1"/>
            <geom name="foot_rr" type="sphere" size="0.016" pos="0 0 -0.1" mass="0.02" rgba="0.2 0.2 0.2 1"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <position name="yaw_fl" joint="yaw_fl" class="yaw"/>
    <position name="lift_fl" joint="lift_fl" class="lift"/>
    <position name="yaw_fr" joint="yaw_fr" class="yaw"/>
    <position name="lift_fr" joint="lift_fr" class="lift"/>
    <position name="yaw_rl" joint="yaw_rl" class="yaw"/>
    <position name="lift_rl" joint="lift_rl" class="lift"/>
    <position name="yaw_rr" joint="yaw_rr" class="yaw"/>
    <position name="lift_rr" joint="lift_rr" class="lift"/>
  </actuator>
  <keyframe>
    <key name="stand" qpos="0 0 0.104 1 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0" ctrl="0 0 0 0 0 0 0 0"/>
  </keyframe>
</mujoco>
