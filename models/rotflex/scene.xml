<mujoco model="rotflex scene">
  <include file="rotflex.xml"/>

  <statistic center="0.1 0 0.1" extent="0.5"/>

  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
    <global azimuth="120" elevation="-25"/>
  </visual>

  <asset>
    <texture type="2d" name="groundplane" builtin="checker" mark="edge" rgb1="0.3 0.33 0.36" rgb2="0.2 0.22 0.25"
             markrgb="0.8 0.8 0.8" width="300" height="300"/>
    <material name="groundplane" texture="groundplane" texuniform="true" texrepeat="5 5" reflectance="0.1"/>
  </asset>

  <worldbody>
    <light name="top" pos="0 0 1.5" dir="0 0 -1" directional="true"/>
    <camera name="overview" pos="0.55 -0.55 0.55" xyaxes="0.707 0.707 0 -0.4 0.4 0.82"/>
    <geom name="floor" size="0.5 0.5 0.05" type="plane" material="groundplane"/>
  </worldbody>
</mujoco>
