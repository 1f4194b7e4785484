"""Index of each component of the 6-DOF plant's truth state s, for the kernels and every reader.

s = [px py pz, vx vy vz, qw qx qy qz, wx wy wz] (NS = 13): position and velocity of the centre
of mass in the ENU world frame (m, m/s, z up), the attitude quaternion that rotates body FLU
vectors into world ENU (scalar first), and the body rates in FLU (rad/s). Numba freezes these
module-level integers into the compiled code, so a named index costs nothing in a kernel.
The paper's 12-state (firmware_py/core/state.py) is a view of it: rigid_body.paper_state.
"""
S_PX, S_PY, S_PZ, S_VX, S_VY, S_VZ, S_QW, S_QX, S_QY, S_QZ, S_WX, S_WY, S_WZ = range(13)
NS = 13

# Groups of components, in x, y, z (or w, x, y, z) order.
S_POS = (S_PX, S_PY, S_PZ)
S_VEL = (S_VX, S_VY, S_VZ)
S_QUAT = (S_QW, S_QX, S_QY, S_QZ)
S_RATE = (S_WX, S_WY, S_WZ)
