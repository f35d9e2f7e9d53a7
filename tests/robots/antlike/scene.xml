<!--
  antlike: a test model written the way public models often are, after Gymnasium's Ant (own
  MJCF, primitives only). What it exercises in `cpgjax robot new`:
  - torque motors (<motor>, gear 8, ctrlrange -1..1: at most 8 N m), unnamed;
  - collision geoms only, all in group 3 (no visual geom): the renderer hides group 3 by
    default;
  - margin="0.01" on every geom (the feet rest 1 cm above the floor while in contact);
  - every leg body at the torso's origin, the hips placed by the joints' pos and the geoms'
    fromto; the shank bodies unnamed;
  - the file is scene.xml, the model is called "antlike".
  Dimensions: torso capsule 0.5 m x 0.16 m, 1.5 kg; hips (yaw, +-35 deg) at x +-0.20, y +-0.12;
  thigh 0.16 m out at 45 deg, 0.15 kg; ankle (lift, +-40 deg) with a shank 0.26 m down and
  out, 0.15 kg. 2.7 kg in all. Joints: armature 0.02, damping 0.1. Timestep 5 ms,
  implicitfast, 20 solver iterations.
-->
<mujoco model="antlike">
  <option timestep="0.005" integrator="implicitfast" iterations="20" ls_iterations="10"/>
  <default>
    <joint armature="0.02" damping="0.1" limited="true"/>
    <geom group="3" margin="0.01" friction="1 0.5 0.5" rgba="0.8 0.6 0.4 1"/>
  </default>
  <worldbody>
    <light pos="0 0 3" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="0 0 0.05" group="3" margin="0" rgba="0.9 0.9 0.9 1"/>
    <body name="torso" pos="0 0 0.3">
      <freejoint name="root"/>
      <geom type="capsule" size="0.08" fromto="-0.25 0 0 0.25 0 0" mass="1.5"/>
    <body pos="0 0 0">
      <joint name="hip_1" type="hinge" axis="0 0 1" pos="0.2 0.12 0" range="-35 35"/>
      <geom type="capsule" size="0.035" fromto="0.2 0.12 0 0.3131 0.2331 0" mass="0.15"/>
      <body pos="0.3131 0.2331 0">
        <joint name="ankle_1" type="hinge" axis="-0.7071 0.7071 0" range="-40 40"/>
        <geom type="capsule" size="0.035" fromto="0 0 0 0.0707 0.0707 -0.24" mass="0.15"/>
      </body>
    </body>
    <body pos="0 0 0">
      <joint name="hip_2" type="hinge" axis="0 0 1" pos="0.2 -0.12 0" range="-35 35"/>
      <geom type="capsule" size="0.035" fromto="0.2 -0.12 0 0.3131 -0.2331 0" mass="0.15"/>
      <body pos="0.3131 -0.2331 0">
        <joint name="ankle_2" type="hinge" axis="0.7071 0.7071 0" range="-40 40"/>
        <geom type="capsule" size="0.035" fromto="0 0 0 0.0707 -0.0707 -0.24" mass="0.15"/>
      </body>
    </body>
    <body pos="0 0 0">
      <joint name="hip_3" type="hinge" axis="0 0 1" pos="-0.2 0.12 0" range="-35 35"/>
      <geom type="capsule" size="0.035" fromto="-0.2 0.12 0 -0.3131 0.2331 0" mass="0.15"/>
      <body pos="-0.3131 0.2331 0">
        <joint name="ankle_3" type="hinge" axis="-0.7071 -0.7071 0" range="-40 40"/>
        <geom type="capsule" size="0.035" fromto="0 0 0 -0.0707 0.0707 -0.24" mass="0.15"/>
      </body>
    </body>
    <body pos="0 0 0">
      <joint name="hip_4" type="hinge" axis="0 0 1" pos="-0.2 -0.12 0" range="-35 35"/>
      <geom type="capsule" size="0.035" fromto="-0.2 -0.12 0 -0.3131 -0.2331 0" mass="0.15"/>
      <body pos="-0.3131 -0.2331 0">
        <joint name="ankle_4" type="hinge" axis="0.7071 -0.7071 0" range="-40 40"/>
        <geom type="capsule" size="0.035" fromto="0 0 0 -0.0707 -0.0707 -0.24" mass="0.15"/>
      </body>
    </body>
    </body>
  </worldbody>
  <actuator>
    <motor joint="hip_1" gear="8" ctrlrange="-1 1"/>
    <motor joint="ankle_1" gear="8" ctrlrange="-1 1"/>
    <motor joint="hip_2" gear="8" ctrlrange="-1 1"/>
    <motor joint="ankle_2" gear="8" ctrlrange="-1 1"/>
    <motor joint="hip_3" gear="8" ctrlrange="-1 1"/>
    <motor joint="ankle_3" gear="8" ctrlrange="-1 1"/>
    <motor joint="hip_4" gear="8" ctrlrange="-1 1"/>
    <motor joint="ankle_4" gear="8" ctrlrange="-1 1"/>
  </actuator>
  <keyframe>
    <key name="stand" qpos="0 0 0.29 1 0 0 0 0 0 0 0 0 0 0 0" ctrl="0 0 0 0 0 0 0 0"/>
  </keyframe>
</mujoco>
