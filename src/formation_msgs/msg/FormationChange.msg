# A formation change accepted at run time, as every node applies it (latched on /formation_changes).

# stamp: when the change was accepted [ROS time]; frame_id: "world".
std_msgs/Header header
# Run this change belongs to (0 = no run id) [-].
uint32 run_id
# Control step from which the change is in effect (t_k = k * control period) [-].
uint64 step
# Number of this change among those accepted at run time, 1, 2, ... [-].
uint32 index
# The change as a canonical JSON entry of a scenario's `changes` list, its step explicit
# (FormationSchedule.with_entry applies it) [-].
string entry
