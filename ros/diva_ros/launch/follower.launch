<launch>
  <!-- The follower on a robot: its camera's image topic in, velocity commands out.
       roslaunch diva_ros follower.launch model:=$PWD/models/diva.npz image:=/front/image_raw -->
  <arg name="model" doc="the model file diva train wrote, by its absolute path: roslaunch runs its nodes in ROS_HOME"/>
  <arg name="image" default="camera/image_raw" doc="the camera's image topic"/>
  <arg name="cmd" default="cmd_vel" doc="the base's velocity command topic"/>
  <arg name="options" default="" doc="more diva ros options, such as --rate 2 --repeat-rate 10"/>
  <node name="diva_follower" pkg="diva_ros" type="diva_follower" output="screen"
        args="--model $(arg model) $(arg options)">
    <remap from="camera/image_raw" to="$(arg image)"/>
    <remap from="cmd_vel" to="$(arg cmd)"/>
  </node>
</launch>
