# Simulator only: the pipe scene's ground truth (softarm_sim.models.pipe), published by sim_hardware
# on sim/pipe_truth. An opaque pipe hides the arm from the motion capture; this is how a pipe
# insertion experiment in simulation knows the insertion depth and whether the tip passed the exit.
# Frame: header.frame_id = arm_base at stage position 0 and angle 0 (the "stage" frame of the
# model: +z down the stage axis, with gravity).
std_msgs/Header header

# Arc coordinate of the arm's tip along the pipe's centreline, m (< 0 before the mouth).
float64 tip_arc
# Centreline length of the pipe, mouth to exit, m.
float64 pipe_length
# Some part of the arm is inside the pipe.
bool entered
# The tip has passed the exit.
bool exited
# Base position along the stage axis (the linear stage), m; base angle about it, rad.
float64 depth
float64 angle
# The load cell: axial (+z) insertion force the base pushes the arm with, beyond its weight, N.
float64 insertion_force
# Nodes of the arm's backbone touching the wall; deepest penetration into it (penalty), m.
int32 contact_nodes
float64 max_penetration
# The arm's backbone, base to tip, m.
geometry_msgs/Point[] backbone
