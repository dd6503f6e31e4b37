# Tracking error of one robot, eq. (3) of the paper, published by that robot's controller.
# Neighbours use it to form the coordination errors sigma_ij = e_i - e_j.

# stamp: time of the robot state the error was computed from [ROS time];
# frame_id: "world" (the earth-fixed frame the error is expressed in).
std_msgs/Header header
# Robot index i, 1..n as in the paper [-].
uint32 robot_id
# Run this message belongs to (the launcher's run id, the nodes' run_id parameter; 0 = no
# run id: a node with run id 0 accepts any) [-]. Messages of another run are ignored and counted.
uint32 run_id
# Control step k the error belongs to (t_k = k * control period) [-].
uint64 step
# x component of e_i = p_i^d - p_i [m; world frame].
float64 ex
# y component of e_i = p_i^d - p_i [m; world frame].
float64 ey
# Heading error theta_i^e = theta_i^d - theta_i [rad; continuous unless the scenario wraps it].
float64 theta_e
