"""Seeded standard normals for the plant's noise kernels: one stream per (seed, vehicle, purpose).

Every random number of the sensor models and of the turbulence is a standard normal drawn
by numpy from `Generator(PCG64(SeedSequence(seed, spawn_key=(vehicle, stream))))`; the
compiled kernels never draw, they read the normals from a buffer row and advance a cursor.
A stream is one sequence whatever the block sizes it is drawn in (numpy's `standard_normal(a)`
then `standard_normal(b)` equals `standard_normal(a + b)`; tested), and each kernel consumes
its stream in a fixed documented order, so a vehicle's noise depends on (seed, vehicle index)
only: the one-vehicle plant, the offline runner and the batch of N vehicles read the same
numbers. Streams of one vehicle are independent of each other (SeedSequence spawn keys), so
turning turbulence on does not change the sensor noise, nor a different sensor rate the gusts.

`NormalBank` holds N such streams as rows of a (N, capacity) array with a cursor each;
`ensure(k)` tops up every row with fewer than k unread normals (the unread ones moved to the
front), which the caller does before a kernel call that may consume up to k.
"""
from __future__ import annotations

import numpy as np

STREAM_SENSORS = 0
STREAM_WIND = 1
STREAM_UNCERTAINTY = 2


def _check_index(name: str, value) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
        raise ValueError(f"{name} must be an integer >= 0, got {value!r}")
    return int(value)


def generator(seed: int, vehicle: int, stream: int) -> np.random.Generator:
    """The Generator of one vehicle's stream (seed and vehicle index: integers >= 0)."""
    seq = np.random.SeedSequence(_check_index("seed", seed),
                                 spawn_key=(_check_index("vehicle index", vehicle),
                                            _check_index("stream", stream)))
    return np.random.Generator(np.random.PCG64(seq))


class NormalBank:
    """N streams of standard normals: `buf` (N, capacity) float64, `cur` (N,) int64."""

    def __init__(self, seed: int, n: int, stream: int, capacity: int, first_vehicle: int = 0):
        if int(n) != n or n < 1 or int(capacity) != capacity or capacity < 1:
            raise ValueError("a normal bank needs n >= 1 vehicles and capacity >= 1")
        self.generators = [generator(seed, first_vehicle + i, stream) for i in range(int(n))]
        self.buf = np.empty((int(n), int(capacity)))
        for i, g in enumerate(self.generators):
            self.buf[i] = g.standard_normal(int(capacity))
        self.cur = np.zeros(int(n), dtype=np.int64)

    @classmethod
    def of_seeds(cls, seeds, stream: int, capacity: int) -> "NormalBank":
        """Row i: vehicle 0 of seed seeds[i] (a batch of flights, each flown as if alone)."""
        bank = cls.__new__(cls)
        bank.generators = [generator(int(s), 0, stream) for s in seeds]
        bank.buf = np.empty((len(bank.generators), int(capacity)))
        for i, g in enumerate(bank.generators):
            bank.buf[i] = g.standard_normal(int(capacity))
        bank.cur = np.zeros(len(bank.generators), dtype=np.int64)
        return bank

    @property
    def capacity(self) -> int:
        return self.buf.shape[1]

    def ensure(self, k: int) -> None:
        """Every row has at least k unread normals afterwards (ValueError if k > capacity)."""
        cap = self.capacity
        if k > cap:
            raise ValueError(f"cannot hold {k} normals ahead in a bank of capacity {cap}")
        if len(self.cur) == 1 and cap - int(self.cur[0]) >= k:     # one vehicle's sensors, each step
            return
        for i in np.flatnonzero(cap - self.cur < k):
            rest = cap - int(self.cur[i])
            self.buf[i, :rest] = self.buf[i, cap - rest:]
            self.buf[i, rest:] = self.generators[i].standard_normal(cap - rest)
            self.cur[i] = 0
