# A velocity command tagged with the control step it belongs to (lockstep mode).
# In real-time mode the same command goes out as geometry_msgs/Twist on /robot{i}/cmd_vel.

# stamp: time of the robot state the command was computed from [ROS time]; frame_id: "robot{i}/base_link".
std_msgs/Header header
# Robot index i, 1..n [-].
uint32 robot_id
# Run this message belongs to (the launcher's run id, the nodes' run_id parameter; 0 = no
# run id: a node with run id 0 accepts any) [-]. Messages of another run are ignored and counted.
uint32 run_id
# Control step k this command is held over (from t_k to t_k+1) [-].
uint64 step
# Forward speed v_i [m/s; body frame].
float64 v
# Angular velocity omega_i [rad/s; body frame].
float64 omega
# Real time only (0 in lockstep, so that lockstep runs stay byte-identical): when the
# controller published its tracking error of this step, and this command, on its host's
# CLOCK_MONOTONIC [ns]. The simulator subtracts them from its own publication and reception
# times to report the latency of each hop (odometry -> error -> command -> simulator); that is
# only meaningful when the controller runs on the simulator's host (another host's monotonic
# clock has another origin: the simulator then reports only its own round trip).
int64 error_sent_ns
int64 sent_ns
