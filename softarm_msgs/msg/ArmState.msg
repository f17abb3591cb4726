# Configuration of the arm in piecewise-constant-curvature coordinates (paper Section 5, Algorithm 2).
# Published on arm/state (measured, by state_estimator) and arm/reference (kappa_target along the
# trajectory, by configuration_controller).
#
# header.frame_id: arm_base. header.stamp: capture time of the measurement it was estimated from
#                  (arm/state) or the time the reference applies to (arm/reference).
std_msgs/Header header

# Sagittal plane angle: rotation of the arm's bending plane about arm_base +z, rad: the rotary
# stage's angle plus state_estimator's plane_angle (0 unless the arm bends between two channels,
# as the C shape's paired allocation at 45 degrees does).
float64 gamma

# Signed curvature kappa_n of each segment in the sagittal plane, 1/m. Positive kappa increases the
# planar tangent angle (turns the tangent from +z toward +x of the rotated segment frame).
float64[] curvature

# Arc length of each segment's actuated region, m.
float64[] length

# Planar tangent angle at each segment's end, rad, measured from planar +x of the sagittal plane
# (planar (x, y) = (x_sag, -z_sag)); the hanging straight arm has tip_angle = 3*pi/2 everywhere.
float64[] tip_angle

# False when the state could not be estimated (occluded marker, outlier frame, no data): the
# controller must hold. When a held state is republished, valid stays true and age > 0.
bool valid

# Optional: age of the measurement this state was computed from, s (0 = fresh; > 0 = held).
float64 age

# Optional: distance of each segment's measured end point from the sagittal plane, m (segment twist,
# an unactuated DOF; empty when not computed).
float64[] out_of_plane
