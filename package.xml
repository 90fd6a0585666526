<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>crog_ros</name>
  <version>0.1.0</version>
  <description>
    Language-guided grasping for a dual-UR5e cell after CROG (CoRL 2023): a perception node that turns
    RGB-D plus an instruction into a mask and a ranked 4-DoF grasp, a grasp executor (depth projection,
    UR5e IK, Ruckig trajectories), a PyBullet stand-in for the UR driver, and a table-cleaning demo.
  </description>
  <maintainer email="crog-ros@example.org">crog_ros developers</maintainer>
  <license>MIT</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>crog_msgs</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-opencv</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-skimage</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-regex</exec_depend>
  <exec_depend>python3-ftfy</exec_depend>
  <!-- Not in rosdep: installed with pip (see README): torch, pytorch_kinematics, ruckig, pybullet. -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
