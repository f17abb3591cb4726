# The pipe scene (pipe.yaml) with the arm replaced by a chain of rigid links of its segments'
# lengths and diameters, free joints between them (100 x the arm's bending stiffness): the
# confinement comparison of Sec. 6.1 (eqs. 21-28). Expect it to jam in the first bend.
name: pipe_rigid
description: pipe insertion with a rigid-link chain of the arm's size (Sec. 6.1 confinement)
arm: default
seed: 1
time: {physics_rate: 1000.0, real_time_factor: 1.0, state_rate: 50.0}   # the stiff chain steps every 1 ms
pneumatics: {mode: static}
mechanics: {mode: kinematic, gravity: 0.0}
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
rod: {friction: 0.3, n_nodes: 41, dt: 0.001, mass_scale: 100.0, rigid_chain: 100.0}
