"""ROS 2 side: QoS, topic table, message conversion, node runner, nodes."""
