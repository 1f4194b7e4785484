"""Index of each component of the paper's state vector X, for the kernels and every reader.

X = [x, ẋ, y, ẏ, z, ż, φ, φ̇, θ, θ̇, ψ, ψ̇] (ENU world, FLU body, z up; quad_model.py): each
position or angle followed by its rate. Numba freezes these module-level integers into the
compiled code, so a named index costs nothing in a kernel.
"""
X_X, X_VX, X_Y, X_VY, X_Z, X_VZ, X_PHI, X_P, X_THETA, X_Q, X_PSI, X_R = range(12)
NX = 12

# Groups of components, in x, y, z (or roll, pitch, yaw) order.
X_POS = (X_X, X_Y, X_Z)
X_VEL = (X_VX, X_VY, X_VZ)
X_ATT = (X_PHI, X_THETA, X_PSI)
X_RATE = (X_P, X_Q, X_R)
