<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>wpmec_bringup</name>
  <version>0.1.0</version>
  <description>WPMEC bringup: what starts and drives the system: the wpmec command, the node list and launch file, run supervision, experiments, introspection, bag replay and comparison.</description>
  <maintainer email="dev@wpmec.invalid">wpmec developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>wpmec_msgs_py</exec_depend>
  <exec_depend>wpmec_sim</exec_depend>
  <exec_depend>wpmec_scheduler</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <!-- launch/wpmec.launch.py (ros2 launch, full ROS 2 installs only) -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
