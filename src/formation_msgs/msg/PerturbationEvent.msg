# A perturbation the simulator applied: a robot displaced at once (service call or scheduled).

# stamp: time at which the displacement took effect [ROS time]; frame_id: "world".
std_msgs/Header header
# Robot index i, 1..n [-].
uint32 robot_id
# Control step whose state was displaced (lockstep), or the simulator tick (real time) [-].
uint64 step
# Displacement along x [m; world frame].
float64 dx
# Displacement along y [m; world frame].
float64 dy
# Heading change [rad].
float64 dtheta
# Pose after the displacement: x [m; world frame].
float64 x
# Pose after the displacement: y [m; world frame].
float64 y
# Pose after the displacement: heading [rad; continuous].
float64 theta
# Where it came from: "service" (a /perturb call) or "scheduled" (the scenario file).
string source
