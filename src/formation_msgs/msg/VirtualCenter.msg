# Reference state of the virtual centre at one time: everything a robot needs, together with
# its own formation offset l_i^d(t), to compute p_i^d, v_i^d and omega_i^d exactly (eq. (2)).

# stamp: the time t this reference is for [ROS time]; frame_id: "world".
std_msgs/Header header
# Run this message belongs to (the launcher's run id, the nodes' run_id parameter; 0 = no
# run id: a node with run id 0 accepts any) [-]. Messages of another run are ignored and counted.
uint32 run_id
# Formation changes accepted at run time (on /formation_changes) before this reference went out:
# a node computes this step only after applying that many, so that every node uses the same
# configuration at every step [-].
uint32 changes
# Control step k this reference is for (t_k = k * control period) [-].
uint64 step
# Position x_vc^d(t) [m; world frame].
float64 x
# Position y_vc^d(t) [m; world frame].
float64 y
# Heading theta_vc^d(t) [rad; world frame, continuous, not wrapped].
float64 theta
# First time derivative of x_vc^d [m/s; world frame].
float64 dx
# First time derivative of y_vc^d [m/s; world frame].
float64 dy
# First time derivative of theta_vc^d [rad/s].
float64 dtheta
# Second time derivative of x_vc^d [m/s^2; world frame].
float64 ddx
# Second time derivative of y_vc^d [m/s^2; world frame].
float64 ddy
# Second time derivative of theta_vc^d [rad/s^2].
float64 ddtheta
