<mujoco model="clutter_table">
  <!-- The table of every Franka clutter scene (harness/arm/scene.py). Its top is the plane
       z = 0 and the robot base (panda0_link0, from the gymnasium-robotics wheel) stands at the
       origin, 0.3 m in from the back edge. Obstacles are added on top from scene.json. Lights
       and cameras are for the viewer and videos only. -->
  <worldbody>
    <body name="viewer">  <!-- static: no joint, no geom, no mass -->
      <light name="key" pos="0.4 -0.6 1.6" dir="0 0.35 -1" diffuse="0.6 0.6 0.6" directional="false"/>
      <light name="fill" pos="0.4 0.6 1.4" dir="0 -0.35 -1" diffuse="0.3 0.3 0.3" directional="false"/>
      <camera name="front" pos="2.2 0 1.0" xyaxes="0 1 0 -0.42 0 0.91"/>
      <camera name="top" pos="0.45 0 2.4" xyaxes="0 1 0 -1 0 0"/>
    </body>
    <geom name="table" type="box" size="0.7 0.8 0.025" pos="0.4 0 -0.025" rgba="0.55 0.45 0.35 1"/>
  </worldbody>
</mujoco>
