"""Index of each component of a reference row, for the kernels and every reader.

ref = [xd, yd, zd, vxd, vyd, vzd, axd, ayd, azd, ψd, ψ̇d] (paper frame, z up): what the
trajectories (trajectories.py) and the navigator's paths (nav/path.py) produce and the
position loop and the SMC on z consume. Numba freezes these integers into the compiled code.
"""
(REF_X, REF_Y, REF_Z, REF_VX, REF_VY, REF_VZ, REF_AX, REF_AY, REF_AZ, REF_PSI,
 REF_PSI_RATE) = range(11)
NREF = 11

# Groups of components, as slices of a row.
REF_POS = slice(REF_X, REF_Z + 1)
REF_VEL = slice(REF_VX, REF_VZ + 1)
REF_ACC = slice(REF_AX, REF_AZ + 1)
