# Error between a predicted and a measured RobotShape (topic shape/error), compared at common
# arc lengths. Distances are Euclidean, between backbone points in tdct_base [m].

# stamp: stamp of the measured shape compared; frame_id: frame the points were compared in
# (normally "tdct_base").
std_msgs/Header header

# Root-mean-square of the point-wise position errors [m], >= 0.
float64 rmse

# Position error at the tip, s = L [m], >= 0.
float64 tip_error

# Largest point-wise position error [m], >= 0.
float64 max_error

# Number of points compared [-].
uint32 point_count
