# Backbone shape of the robot, sampled along its arc length (predicted by the model node on
# shape/predicted, measured by the FBGS node on shape/measured).
# All poses are expressed in header.frame_id, normally FRAME_BASE ("tdct_base": origin at the
# base of the soft body, z along the unloaded backbone, tendon 1 at +y). SI units.

# Default frame of the poses.
string FRAME_BASE="tdct_base"

# stamp: time the shape refers to (actuation sample time for a prediction, acquisition time
# for a measurement); frame_id: frame of every pose below.
std_msgs/Header header

# Arc length s of each sample, measured along the backbone from the base [m]; 0 <= s <= L,
# non-decreasing; same length as poses.
float64[] arc_length

# Backbone pose at each arc length, in header.frame_id: position = backbone centre-line point
# [m]; orientation = unit quaternion mapping the local material frame (z = backbone tangent,
# y = towards tendon 1 at s = 0) to header.frame_id [-].
geometry_msgs/Pose[] poses
