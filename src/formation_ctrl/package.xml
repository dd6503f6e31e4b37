<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>formation_ctrl</name>
  <version>0.2.0</version>
  <description>Distributed formation control of unicycle robots (Sadowska et al.): the pure control core and reference simulator, the per-robot controller and virtual-centre nodes, the node runner and stack launcher, recording, replay and analysis.</description>
  <maintainer email="maintainers@formation-ctrl.dev">Formation control maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- ROS packages the code imports (checked by tests/unit/test_imports.py). -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>formation_msgs</exec_depend>
  <exec_depend>tf2_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <!-- Python libraries (rosdep keys; pinned versions in requirements.txt). -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-sympy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-mcap-pip</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <exec_depend>python3-foxglove-sdk-pip</exec_depend>
  <exec_depend>python3-zstandard</exec_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
