<?xml version="1.0"?>
<package format="2">
  <name>diva_ros</name>
  <version>0.2.0</version>
  <description>
    roslaunch's way to diva's ROS 1 nodes: the follower (`diva ros`) and the simulated lab
    (`diva sim-ros`). Nothing here is built: the nodes are the `diva` command of the Python
    environment roslaunch runs in. Put this folder's parent on ROS_PACKAGE_PATH, not in a catkin
    workspace (there is no CMakeLists.txt for catkin_make to build).
  </description>
  <maintainer email="diva-developers@example.invalid">The diva developers</maintainer>
  <license>MIT</license>
  <exec_depend>rospy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>rosgraph</exec_depend>
</package>
