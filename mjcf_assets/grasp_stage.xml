<mujoco model="grasp_stage">
  <!-- The stage every grasp scene is composed on (harness/sim/scene.py: compose_grasp_spec).
       The object frame is the world frame at t = 0: the object body sits at the origin with
       identity orientation, on a free joint, and grasps are written in its frame. The hand
       comes from the robot's MJCF (the gymnasium-robotics wheel); its builder
       (harness/sim/hands.py) makes the body the hand hangs from into the mocap body named
       below, so the root is held exactly where a grasp puts it, and composition checks that
       the hand provides it. Lights and cameras are for the viewer and videos only. -->
  <option gravity="0 0 0"/>
  <visual>
    <global offwidth="640" offheight="480"/>
  </visual>
  <worldbody>
    <body name="viewer">  <!-- static: no joint, no geom, no mass -->
      <light name="key" pos="0.4 -0.4 0.8" dir="-0.45 0.45 -0.75" diffuse="0.6 0.6 0.6" directional="false"/>
      <light name="fill" pos="-0.4 0.4 0.6" dir="0.5 -0.5 -0.6" diffuse="0.3 0.3 0.3" directional="false"/>
      <camera name="front" pos="0 -0.42 0.15" xyaxes="1 0 0 0 0.34 0.94"/>
      <camera name="side" pos="0.42 0 0.15" xyaxes="0 1 0 -0.34 0 0.94"/>
      <camera name="top" pos="0 0 0.5" xyaxes="1 0 0 0 1 0"/>
    </body>
    <body name="hand_mount" mocap="true"/>
    <body name="object">
      <freejoint name="object_root"/>
      <!-- a placeholder so this file opens alone; the code takes the frame and the joint, and
           the object's parts bring their own mass (density x volume) -->
      <inertial pos="0 0 0" mass="0.1" diaginertia="1e-5 1e-5 1e-5"/>
    </body>
  </worldbody>
</mujoco>
