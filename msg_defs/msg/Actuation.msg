# Actuation state of the robot: tendon tensions and Nitinol insertion depth (measured, or the
# input of a model solve). SI units.

# stamp: time of the sample; frame_id: unused (scalar quantities), may be empty.
std_msgs/Header header

# Tension of each tendon [N], >= 0, index i = tendon i+1 (tendon 1 at +y in tdct_base,
# numbered counter-clockwise seen from the tip).
float64[] tendon_tensions

# Insertion depth d of the Nitinol tube [m]: overlap length measured from the base of the soft
# body along the backbone, 0 <= d <= L.
float64 insertion_depth
