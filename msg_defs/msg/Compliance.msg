# Tip compliance of the robot: linear tip displacement per unit tip force, at a given actuation
# state. Expressed in header.frame_id (normally "tdct_base"). SI units.

# stamp: time of the actuation state it was computed for; frame_id: frame of matrix and axes.
std_msgs/Header header

# 3x3 translational compliance matrix C [m/N], row-major (C[3*i + j] = d p_i / d f_j), where p
# is the tip position and f the tip force, both in header.frame_id.
float64[9] matrix

# Eigenvalues of the symmetric part of C [m/N], ascending (stiffest direction first).
float64[3] eigenvalues

# Unit eigenvectors of the symmetric part of C [-], in header.frame_id; axes[i] belongs to
# eigenvalues[i]. These are the principal axes of the compliance ellipsoid.
geometry_msgs/Vector3[3] axes
