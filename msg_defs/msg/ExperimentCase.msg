# One case of an experiment run by experiment_runner (topic experiment/case): the commanded
# inputs the robot is brought to before recording. SI units.

# stamp: time the case started; frame_id: frame of tip_wrench (normally "tdct_base").
std_msgs/Header header

# Identifier of the case within the experiment (free text, unique per experiment) [-].
string case_id

# Commanded tension of each tendon [N], >= 0, index i = tendon i+1.
float64[] tendon_tensions

# Commanded Nitinol insertion depth [m], overlap from the base, 0 <= d <= L.
float64 insertion_depth

# Wrench applied to the robot at the tip, in header.frame_id (world-aligned): force [N],
# torque [N*m]; e.g. a 50 g mass with gravity along -y is force (0, -0.4905, 0).
geometry_msgs/Wrench tip_wrench
