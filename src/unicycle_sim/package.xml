<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>unicycle_sim</name>
  <version>0.2.0</version>
  <description>Kinematic unicycle simulator: exact arc integration under held commands, the lockstep and real-time steppers, odometry, the perturbation service and the simulation clock.</description>
  <maintainer email="maintainers@formation-ctrl.dev">Formation control maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- ROS packages the code imports (checked by tests/unit/test_imports.py). -->
  <exec_depend>formation_ctrl</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>tf2_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>formation_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
