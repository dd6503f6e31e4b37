# What one robot's controller computed at one control step (for monitoring and plots).

# stamp: time of the robot state the command was computed from [ROS time]; frame_id: "world".
std_msgs/Header header
# Robot index i, 1..n [-].
uint32 robot_id
# Run this message belongs to (the launcher's run id, the nodes' run_id parameter; 0 = no
# run id: a node with run id 0 accepts any) [-]. Messages of another run are ignored and counted.
uint32 run_id
# Control step k [-].
uint64 step
# Commanded forward speed v_i, eq. (7), after any limit [m/s; body frame].
float64 v
# Commanded angular velocity omega_i, eq. (8), after any limit [rad/s].
float64 omega
# Desired forward speed v_i^d [m/s].
float64 v_desired
# Desired angular velocity omega_i^d [rad/s].
float64 omega_desired
# x component of mu_i = C_i^e e_i + sum_j C_ij sigma_ij [m; world frame, scaled by gains].
float64 mu_x
# y component of mu_i [m; world frame, scaled by gains].
float64 mu_y
# This robot's share of V, eq. (9): 1/2 (theta_e^2 + e^T C^e e + 1/2 sum_j sigma^T C_ij sigma) [-].
float64 lyapunov_share
# Number of neighbours whose tracking error for this step was missing or stale [-].
uint32 missing_neighbours
# True if an actuator limit clipped v or omega at this step [-].
bool saturated
# Neighbour messages dropped since the start: a robot_id other than the topic's robot, a
# non-finite value, or a step outside the window of steps the controller keeps [-].
uint64 rejected_messages
# Messages of another run (another run_id) ignored since the start [-].
uint64 stray_messages
# True if the safety filter changed the command at this step [-].
bool filtered
# True if the safety filter found no safe command within the limits and braked instead [-].
bool fallback
