cmake_minimum_required(VERSION 3.16)
project(tf2_msgs)

# Only tf2_msgs/msg/TFMessage of upstream ROS 2 Jazzy's tf2_msgs (which is not on PyPI), with
# upstream's package name, type name and fields: same DDS type and RIHS01 hash, so /tf and
# /tf_static interoperate with tf2 tools (tests/unit/test_tf.py checks the hash).
find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(geometry_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/TFMessage.msg"
  DEPENDENCIES geometry_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
