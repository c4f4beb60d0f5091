<!--
  What only the camera needs, around cervix_full.xml: lights, headlight, the offscreen
  buffer and four fixed cameras (as MuJoCo Menagerie's scene.xml files do around a robot).
  The simulation never loads it; it is for videos and for the interactive viewer:
    python -m mujoco.viewer --mjcf models/scene_full.xml
  Devices (balloon, traction motors) are attached to the model with mujoco.MjSpec, as for
  a simulation, and can be attached to this scene the same way.
-->
<mujoco model="cervix_full scene">
  <include file="cervix_full.xml"/>

  <visual>
    <!-- Soft ambient light from the headlight; 1280 x 720 video frames off-screen. -->
    <headlight ambient="0.25 0.25 0.25"/>
    <global offwidth="1280" offheight="720" azimuth="120" elevation="-20"/>
  </visual>

  <worldbody>
    <!--
      No shadows: they cost 4x the frame time in software rendering. "top" is the light
      the model file used to carry; "key" and "fill" light the cervix from the side.
    -->
    <light name="top" pos="0 0 0.3" dir="0 0 -1" castshadow="false"/>
    <light name="key" pos="0.15 -0.15 0.25" dir="-0.5 0.5 -0.8" diffuse="0.6 0.6 0.6"
           castshadow="false"/>
    <light name="fill" pos="-0.15 0.1 -0.2" dir="0.5 -0.3 0.8" diffuse="0.3 0.3 0.35"
           castshadow="false"/>

    <!--
      Cameras on the os, framed on the cervix width r = l + s_init = 2.25 cm (Table 1):
      each is the free camera looking at (0, 0, 0.05 r) from (azimuth, elevation) at a
      distance d r, written as a fixed camera: pos = lookat - d r forward, with
      forward = (cos el cos az, cos el sin az, sin el) and world z up. fovy 45 as the
      free camera's (visual/global fovy). For another l + s_init every pos scales with r.
    -->
    <!--
      sagittal: azimuth 90, elevation 0, distance 5.2 r, looking at (0, 0, -0.33 r): the
      plane of arms 0 and 2 face on, for the sectioned anatomy (docs/rendering.md).
    -->
    <camera name="sagittal" pos="0 -0.117 -0.007425" fovy="45" xyaxes="1 0 0 0 0 1"/>
    <!-- oblique: azimuth 135, elevation -28, distance 6.2 r -->
    <camera name="oblique" pos="0.0870951831 -0.0870951831 0.066616283" fovy="45"
            xyaxes="0.707106781 0.707106781 0 -0.331966526 0.331966526 0.882947593"/>
    <!-- side: azimuth 90, elevation -4, distance 6.0 r -->
    <camera name="side" pos="0 -0.134671147 0.010542124" fovy="45"
            xyaxes="1 0 0 0 0.0697564737 0.99756405"/>
    <!-- below: azimuth 135, elevation 62, distance 5.4 r -->
    <camera name="below" pos="0.0403339329 -0.0403339329 -0.106153133" fovy="45"
            xyaxes="0.707106781 0.707106781 0 0.62433823 -0.62433823 0.469471563"/>
    <!-- cutaway: azimuth 90, elevation -18, distance 5.6 r -->
    <camera name="cutaway" pos="0 -0.119833121 0.0400611413" fovy="45"
            xyaxes="1 0 0 0 0.309016994 0.951056516"/>
  </worldbody>
</mujoco>
