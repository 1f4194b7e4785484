"""Reference trajectories of the paper, as pure functions of time.

Each returns an array (len(t), NREF): [xd, yd, zd, vxd, vyd, vzd, axd, ayd, azd, psid, psird]
in the paper's z-up frame (indices: reference.py). Velocities and accelerations are exact derivatives
(used by the feed-forward and by the SMC on z).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from firmware_py.core.reference import (NREF, REF_AX, REF_AY, REF_AZ, REF_VX, REF_VY, REF_VZ, REF_X,
                                        REF_Y, REF_Z)


@dataclass(frozen=True)
class Helix:
    """Eqs (41)-(43): x = r cos(w t) + cx, y = r sin(w t) + cy, z = climb t."""
    cx: float = 10.0
    cy: float = 10.0
    radius: float = 10.0
    rate: float = 0.1          # rad/s
    climb: float = 0.1         # m/s
    z0: float = 0.0

    def __call__(self, t) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t, float))
        w, r = self.rate, self.radius
        out = np.zeros((t.size, NREF))
        c, s = np.cos(w * t), np.sin(w * t)
        out[:, REF_X] = r * c + self.cx
        out[:, REF_Y] = r * s + self.cy
        out[:, REF_Z] = self.z0 + self.climb * t
        out[:, REF_VX] = -r * w * s
        out[:, REF_VY] = r * w * c
        out[:, REF_VZ] = self.climb
        out[:, REF_AX] = -r * w * w * c
        out[:, REF_AY] = -r * w * w * s
        return out


def _quintic(u):
    """Smooth 0 -> 1 on u in [0, 1] with zero velocity and acceleration at both ends."""
    u = np.clip(u, 0.0, 1.0)
    p = 10 * u**3 - 15 * u**4 + 6 * u**5
    dp = 30 * u**2 - 60 * u**3 + 30 * u**4
    ddp = 60 * u - 180 * u**2 + 120 * u**3
    return p, dp, ddp


@dataclass(frozen=True)
class Square:
    """The paper's closed square of `side` m at `height` m, flown as steps.

    A smooth climb to the height over `climb_s` (the paper does not say how it took
    off), then the horizontal reference jumps to the next corner every `leg_s`,
    starting at `first_corner_s`: (0,0) -> (s,0) -> (s,s) -> (0,s) -> (0,0).
    """
    side: float = 10.0
    height: float = 5.0
    climb_s: float = 6.0
    first_corner_s: float = 10.0
    leg_s: float = 20.0
    x0: float = 0.0
    y0: float = 0.0

    def corners(self) -> list[tuple[float, float]]:
        s = self.side
        return [(self.x0, self.y0), (self.x0 + s, self.y0), (self.x0 + s, self.y0 + s),
                (self.x0, self.y0 + s), (self.x0, self.y0)]

    def __call__(self, t) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t, float))
        out = np.zeros((t.size, NREF))
        p, dp, ddp = _quintic(t / self.climb_s)
        out[:, REF_Z] = self.height * p
        out[:, REF_VZ] = self.height * dp / self.climb_s
        out[:, REF_AZ] = self.height * ddp / self.climb_s**2
        corners = np.array(self.corners())
        idx = np.where(t < self.first_corner_s, 0,
                       1 + ((t - self.first_corner_s) // self.leg_s).astype(int))
        idx = np.clip(idx, 0, len(corners) - 1)
        out[:, REF_X] = corners[idx, 0]
        out[:, REF_Y] = corners[idx, 1]
        return out


@dataclass(frozen=True)
class Hover:
    x: float = 0.0
    y: float = 0.0
    z: float = 2.0
    climb_s: float = 4.0

    def __call__(self, t) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t, float))
        out = np.zeros((t.size, NREF))
        p, dp, ddp = _quintic(t / self.climb_s)
        out[:, REF_X] = self.x
        out[:, REF_Y] = self.y
        out[:, REF_Z] = self.z * p
        out[:, REF_VZ] = self.z * dp / self.climb_s
        out[:, REF_AZ] = self.z * ddp / self.climb_s**2
        return out


TRAJECTORIES = {"helix": Helix, "square": Square, "hover": Hover}


def make_trajectory(name: str, **params):
    if name not in TRAJECTORIES:
        raise ValueError(f"unknown trajectory {name!r}: choose one of {sorted(TRAJECTORIES)}")
    return TRAJECTORIES[name](**params)
