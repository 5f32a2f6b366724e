<launch>
  <!-- The follower driving the simulated lab over ROS: the lab's episodes, then both stop.
       roslaunch diva_ros follow_sim.launch model:=$PWD/models/diva.npz episodes:=5 -->
  <arg name="model" doc="the model file diva train wrote, by its absolute path: roslaunch runs its nodes in ROS_HOME"/>
  <arg name="episodes" default="5" doc="seeded episodes of the lab"/>
  <arg name="sim_options" default="" doc="more diva sim-ros options, such as --max-steps 100"/>
  <arg name="options" default="" doc="more diva ros options"/>
  <node name="diva_sim" pkg="diva_ros" type="diva_sim" output="screen" required="true"
        args="--episodes $(arg episodes) $(arg sim_options)"/>
  <node name="diva_follower" pkg="diva_ros" type="diva_follower" output="screen"
        args="--model $(arg model) $(arg options)"/>
</launch>
