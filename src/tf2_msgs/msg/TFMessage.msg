# A set of transforms between coordinate frames (upstream tf2_msgs/msg/TFMessage, field for
# field, so that its RIHS01 type hash and DDS type are upstream's: /tf and /tf_static).
geometry_msgs/TransformStamped[] transforms
