# The pipe insertion of Sec. 6.1.1 (Figs. 20-21): the passive arm pushed through three bent pipe
# segments (5 cm inside diameter, curvature 15.2 1/m) by the linear and the rotary stage under its
# base; a load cell on stage/force, the arm's state inside the opaque pipe on sim/pipe_truth
# (softarm_sim.models.pipe, softarm_sim.pipe_actuators). ASSUMPTION (the paper gives curvature and
# diameter only): each bend turns 90 deg, the first toward +x, the second toward +y (out of the
# first's plane), the third back down; the mouth 4 cm below the hanging arm's tip.
# mocap/endpoints and arm/state show the simulator's unconfined arm model, not the arm in the pipe.
name: pipe
description: pipe insertion (Sec. 6.1.1) - passive arm in a bent pipe, linear + rotary stage, load cell
arm: default
seed: 1
time: {physics_rate: 500.0, real_time_factor: 1.0, state_rate: 50.0}   # the rod steps every 2 ms
pneumatics: {mode: static}
mechanics: {mode: kinematic, gravity: 0.0}
# 0.11 rev/s = 0.6912 rad/s; 2.43 rev = 15.27 rad: the paper's insertion turns the base more than
# the default +-pi (its tether through the stage allowed it), so the travel here is +-20 rad
stage: {max_speed: 0.6912, max_acceleration: 2.0, initial_angle: 0.0, min_angle: -20.0, max_angle: 20.0}
linear_stage: {max_speed: 0.02, max_acceleration: 0.1, initial_position: 0.0, min_position: 0.0, max_position: 0.45}
mocap: {rate: 60.0, noise: 0.0002, latency: 0.0, dropout: 0.0}
pipe:
  inside_diameter: 0.05
  entry_depth: 0.54
  segments:
    - {curvature: 15.2, length: 0.10334, plane: 0.0}
    - {curvature: 15.2, length: 0.10334, plane: 1.5707963267948966}
    - {curvature: 15.2, length: 0.10334, plane: 3.141592653589793}
rod: {friction: 0.3, n_nodes: 41, dt: 0.002, mass_scale: 50.0}
