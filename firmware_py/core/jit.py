"""How the compiled kernels are compiled: one decorator for the small ones.

A call between numba-compiled functions passes each array with its reference count
(atomic increments and decrements), which costs more than the arithmetic of a small
kernel: inlined at numba's IR level, two RK4 steps take 0.30 µs instead of 0.68 µs. So the
per-vehicle kernels are `@kernel` (inlined into whatever calls them, still callable from
Python) and only the loops that Python calls are plain `@njit(cache=True)`.

Numba's disk cache keys on the caller's file: after editing a kernel, `make clean-cache`.
"""
from numba import njit

kernel = njit(cache=True, inline="always")
