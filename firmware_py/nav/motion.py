"""Motion primitives of the navigator: time laws, braking, curves through points.

Everything is built from one piece shape: over a piece of length T the velocity is the
cubic Hermite polynomial between (v0, a0) and (v1, a1), so the position is quartic and the
acceleration continuous inside the piece. A speed change from v to w with zero
acceleration at both ends (a "ramp") then has peak acceleration 1.5 |w - v| / T: with
T = 1.5 |w - v| / accel the peak is exactly `accel` and the ramp covers
0.75 |w² - v²| / accel. A piece is a polynomial of degree <= 5, so the Path's quintic
Hermite intervals reproduce it exactly from its two ends.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

NODE_DT = 0.1        # s: sampling of curved motion for the Path's quintic Hermite table
BRAKE_JERK = 2.0     # m/s³: a brake removes the start acceleration no faster than this
_ARC_SUB = 16        # arc-length grid points per spline interval (each integrated by Gauss-Legendre)
_GL_U, _GL_W = np.polynomial.legendre.leggauss(4)
_GL_U, _GL_W = (_GL_U + 1.0) / 2.0, _GL_W / 2.0

Motion = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]]   # t -> pos, vel, acc (T, n)


@dataclass(frozen=True)
class Piece:
    """Velocity from (v0, a0) to (v1, a1) over duration (each (n,))."""
    duration: float
    v0: np.ndarray
    a0: np.ndarray
    v1: np.ndarray
    a1: np.ndarray

    @staticmethod
    def rest(duration: float, n: int) -> Piece:
        z = np.zeros(n)
        return Piece(duration, z, z, z, z)

    def displacement(self) -> np.ndarray:
        T = self.duration
        return T * ((self.v0 + self.v1) / 2.0 + (self.a0 - self.a1) * T / 12.0)


@dataclass(frozen=True, eq=False)
class Track:
    """Pieces laid end to end from p_start: continuous position and velocity. Outside
    [0, duration] it holds the ends (all tracks built here end at rest)."""
    knots: np.ndarray     # (m+1,) piece boundaries, knots[0] = 0
    p0: np.ndarray        # (m, n) position at each piece's start
    coef: np.ndarray      # (m, 4, n): v0, a0*T, v1, a1*T
    T: np.ndarray         # (m,)

    @classmethod
    def of(cls, pieces: Sequence[Piece], p_start) -> Track:
        """Without pieces (of any length): 1 s at rest at p_start."""
        p_start = np.atleast_1d(np.asarray(p_start, float))
        pieces = [pc for pc in pieces if pc.duration > 1e-9] or [Piece.rest(1.0, p_start.size)]
        T = np.array([pc.duration for pc in pieces])
        steps = np.array([pc.displacement() for pc in pieces])
        p0 = p_start + np.concatenate([np.zeros((1, p_start.size)), np.cumsum(steps, axis=0)[:-1]])
        coef = np.array([[pc.v0, pc.a0 * pc.duration, pc.v1, pc.a1 * pc.duration] for pc in pieces])
        return cls(np.concatenate([[0.0], np.cumsum(T)]), p0, coef, T)

    @property
    def duration(self) -> float:
        return float(self.knots[-1])

    def end(self) -> np.ndarray:
        return self(np.array([self.duration]))[0][0]

    def __call__(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        k = np.clip(np.searchsorted(self.knots, t, "right") - 1, 0, self.T.size - 1)
        T = self.T[k]
        u = (np.clip(t - self.knots[k], 0.0, T) / T)[:, None]
        u2, u3 = u * u, u * u * u
        c = self.coef[k]
        # Hermite basis of the velocity (h), its integral (H) and its derivative (d)
        h = (1 - 3 * u2 + 2 * u3, u - 2 * u2 + u3, 3 * u2 - 2 * u3, u3 - u2)
        H = (u - u3 + u2 * u2 / 2, u2 / 2 - 2 * u3 / 3 + u2 * u2 / 4, u3 - u2 * u2 / 2, u2 * u2 / 4 - u3 / 3)
        d = (6 * u2 - 6 * u, 1 - 4 * u + 3 * u2, 6 * u - 6 * u2, 3 * u2 - 2 * u)
        vel = sum(h[i] * c[:, i] for i in range(4))
        pos = self.p0[k] + T[:, None] * sum(H[i] * c[:, i] for i in range(4))
        acc = sum(d[i] * c[:, i] for i in range(4)) / T[:, None]
        return pos, vel, acc


def brake(v0, a0, decel: float) -> Piece | None:
    """Velocity (n,) and acceleration to rest in one piece, peak |acc| <= max(decel, |a0|).

    With a0 = 0 the duration is 1.5 |v0| / decel and the stop distance 0.75 v0² / decel
    (1.5 x the bang-bang v0² / (2 decel): the price of a continuous acceleration).
    Otherwise the shortest duration meeting the bound, and at least |a0| / BRAKE_JERK, is
    searched on a 2 % grid.
    """
    v0, a0 = np.asarray(v0, float), np.asarray(a0, float)
    nv, na = float(np.linalg.norm(v0)), float(np.linalg.norm(a0))
    if nv < 1e-9 and na < 1e-9:
        return None
    zero = np.zeros_like(v0)
    if na < 1e-9:
        return Piece(1.5 * nv / decel, v0, zero, zero, zero)
    bound = max(decel, na) * (1 + 1e-9)
    u = np.linspace(0.0, 1.0, 65)[:, None]
    T = max(nv / bound, na / BRAKE_JERK)        # nv / bound: the mean deceleration is below the peak
    for _ in range(400):
        acc = (6 * u * u - 6 * u) * v0 / T + (1 - 4 * u + 3 * u * u) * a0
        if np.linalg.norm(acc, axis=1).max() <= bound:
            break
        T *= 1.02
    return Piece(T, v0, a0, zero, zero)


def profile(lengths: Sequence[float], caps: Sequence[float], accel: float) -> tuple[list[Piece], list[float]]:
    """1-D time law from rest over consecutive sections to rest: section j flown at up to
    caps[j], speed changed by ramps (peak `accel`); a ramp up starts at a section's start,
    a ramp down ends at its end. Returns the pieces and the time each section ends.

    The speeds at the section boundaries are the largest that forward and backward passes
    allow (a ramp from v to w needs 0.75 |w² - v²| / accel), so every section fits.
    """
    K = 0.75 / accel
    m = len(lengths)
    u = np.zeros(m + 1)
    u[1:-1] = np.minimum(caps[:-1], caps[1:])
    for j in range(1, m + 1):
        u[j] = min(u[j], math.sqrt(u[j - 1] ** 2 + lengths[j - 1] / K))
    for j in range(m - 1, -1, -1):
        u[j] = min(u[j], math.sqrt(u[j + 1] ** 2 + lengths[j] / K))
    pieces, ends, t = [], [], 0.0
    for j in range(m):
        peak = min(caps[j], math.sqrt((lengths[j] / K + u[j] ** 2 + u[j + 1] ** 2) / 2))
        cruise = max(0.0, lengths[j] - K * (2 * peak ** 2 - u[j] ** 2 - u[j + 1] ** 2)) / peak
        for T, v0, v1 in ((1.5 * (peak - u[j]) / accel, u[j], peak), (cruise, peak, peak),
                          (1.5 * (peak - u[j + 1]) / accel, peak, u[j + 1])):
            if T > 1e-9:
                pieces.append(Piece(T, np.array([v0]), np.zeros(1), np.array([v1]), np.zeros(1)))
                t += T
        ends.append(t)
    return pieces, ends


def curve_motion(points: np.ndarray, caps: Sequence[float], accel: float
                 ) -> tuple[float, np.ndarray, Motion, list[float]]:
    """Fly from rest through points (n, 3; consecutive ones distinct) to rest.

    The curve is the natural cubic spline (C2, least bending) through the points in chord
    length; two points give the straight line. It is re-timed by arc length with
    `profile`, section j (points j -> j+1) capped at caps[j] and at sqrt(accel / kappa_max)
    so the lateral acceleration v² kappa stays within accel too.
    Returns (duration, sample times, motion(t), time at each point).
    """
    from scipy.interpolate import CubicSpline      # 0.5 s to import: paid by the flights that use it
    lam = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])
    spline = CubicSpline(lam, points, bc_type="natural")
    d1, d2 = spline.derivative(1), spline.derivative(2)

    def arc(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        x = a[:, None] + (b - a)[:, None] * _GL_U
        return (b - a) * (np.linalg.norm(d1(x), axis=-1) @ _GL_W)

    sub = lam[:-1, None] + np.diff(lam)[:, None] * (np.arange(_ARC_SUB) / _ARC_SUB)
    grid = np.append(sub.ravel(), lam[-1])
    S = np.concatenate([[0.0], np.cumsum(arc(grid[:-1], grid[1:]))])
    g1, g2 = d1(grid), d2(grid)
    kappa = np.linalg.norm(np.cross(g1, g2), axis=1) / np.linalg.norm(g1, axis=1) ** 3
    kmax = np.maximum.reduceat(kappa[:-1], np.arange(0, grid.size - 1, _ARC_SUB))
    kmax = np.maximum(kmax, kappa[_ARC_SUB::_ARC_SUB])          # each section's end point too
    caps = np.minimum(caps, np.sqrt(accel / np.maximum(kmax, 1e-12)))
    pieces, ends = profile(np.diff(S[::_ARC_SUB]), caps, accel)
    law = Track.of(pieces, [0.0])

    def motion(t: np.ndarray):
        s, sd, sdd = (c[:, 0] for c in law(t))
        l = np.interp(s, S, grid)
        for _ in range(2):       # Newton on S(l) = s from the grid's linear guess
            k = np.clip(np.searchsorted(grid, l, "right") - 1, 0, grid.size - 2)
            l = np.clip(l - (S[k] + arc(grid[k], l) - s) / np.linalg.norm(d1(l), axis=1), 0.0, lam[-1])
        p1, p2 = d1(l), d2(l)
        speed = np.linalg.norm(p1, axis=1)[:, None]
        tangent = p1 / speed
        bend = (p2 - np.sum(p2 * tangent, axis=1, keepdims=True) * tangent) / speed ** 2
        return spline(l), tangent * sd[:, None], tangent * sdd[:, None] + bend * (sd * sd)[:, None]

    nodes = np.union1d(np.arange(0.0, law.duration, NODE_DT), law.knots)
    return law.duration, nodes, motion, [0.0] + ends
