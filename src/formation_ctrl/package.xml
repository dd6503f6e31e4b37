<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>formation_ctrl</name>
  <version>0.1.0</version>
  <description>Distributed formation control of unicycle robots (Sadowska et al.): the pure control core, the reference simulator, the per-robot controller and virtual-centre nodes, and the recording tools.</description>
  <maintainer email="maintainers@formation-ctrl.dev">Formation control maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>formation_msgs</exec_depend>
  <exec_depend>unicycle_sim</exec_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
