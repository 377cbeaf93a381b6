# Tendon tension setpoint for the tendon driver (topic tendons/tension_setpoint). SI units.

# stamp: time the setpoint was issued; frame_id: unused, may be empty.
std_msgs/Header header

# Desired tension of each tendon [N], >= 0, index i = tendon i+1 (tendon 1 at +y in tdct_base,
# numbered counter-clockwise seen from the tip).
float64[] tensions
