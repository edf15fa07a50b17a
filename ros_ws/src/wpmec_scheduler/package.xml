<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>wpmec_scheduler</name>
  <version>0.1.0</version>
  <description>WPMEC schedulers: MURAL device scheduling (alpha*, tau*), Distral multi-task soft Q-learning, baselines, training, and the device-scheduler and policy nodes.</description>
  <maintainer email="dev@wpmec.invalid">wpmec developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>wpmec_msgs_py</exec_depend>
  <exec_depend>wpmec_sim</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <!-- pip-only dependencies (no rosdep key on Jazzy): torch -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
