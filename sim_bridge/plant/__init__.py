"""The plant: rigid-body dynamics, motors and the physical faults (pure numpy/numba)."""
