"""One control period of the AFTC autopilot for N vehicles: the firmware's core.

Order within a period (measurement x_k in, rotor commands w_k out):
  1. observer: propagate over the last period, new error and injection v_eq
  2. FDI: loss estimate from v_eq and the last command, detection, isolation (or,
     with a detector plug-in, fdi_plugin.py, the plug-in's of the last period)
  3. position loop -> desired attitude; SMC -> U_R; reconfiguration gains from
     the *estimated* loss; allocation with saturation -> w_k
  or, once a rotor is found lost altogether (rotor_loss.py, its own detector every period):
     the relaxed hover on the three rotors left, flying its own hold-and-land target
The core sees the measured state only. It has no access to the plant's faults.

`CoreState` holds the per-vehicle arrays; `step` updates them in place (they are
the firmware's memory; callers copy a state to branch it).
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from firmware_py.airframe import Airframe
from firmware_py.core.allocation import allocate, motor_gains
from firmware_py.core.config import (FDI_DELAY, FDI_METHOD, FDI_MTAU, FMAX, RECONF, RL_DESCENT, RL_HOLD, RL_KD,
                                     RL_KN, RL_KP, RL_KW, RL_MODE, RL_PERSIST, RL_RHO, RL_SPEED, RL_THR, RL_TILT,
                                     RL_WIN, CoreConfig)
from firmware_py.core.fdi import (AIRBORNE_S, DETECTED, NDET, NFDI, R_ACC, R_ADAPT, R_EXT, R_EXT_ISO, R_EXT_LOSS,
                                  R_EXT_SCALE, R_EXT_T, R_SCALE, R_SMAX, RESIDUAL, T_DETECT, fdi_update,
                                  loss_by_inversion, loss_by_polynomial, loss_by_residual)
from firmware_py.core.jit import kernel, vehicle_loop
from firmware_py.core.observer import VEL, injection, observer_update
from firmware_py.core.position_loop import desired_attitude
from firmware_py.core.reference import REF_AZ, REF_VZ, REF_Z
from firmware_py.core.rotor_loss import (NRL, OFF, RL_LOST, RL_PHASE, RL_SHARE, declare, relaxed_hover,
                                         total_loss_update)
from firmware_py.core.smc import smc_controls
from firmware_py.core.state import NX, X_Z

# Columns of the diagnostics array.
D_U = 0          # U_R, 4
D_ATT = 4        # phi_d, theta_d, psi_d
D_INJ = 7        # observer injection v_eq, 6
D_FRAW = 13      # raw loss estimate, 4
D_FAPP = 17      # loss used by the reconfiguration, 4
D_S = 21         # sliding variables, 4
D_FFILT = 25     # filtered loss estimate (what detection looks at), 4
D_SCALE = 29     # the residual detector's thrust scale (1: as modelled; NaN other methods)
D_STAT = 30      # each motor's test statistic's largest value so far, 4: its CUSUM (residual), its
                 # time above FDI_THR (others)
D_RL_PHASE = 34  # the rotor-loss recovery's phase (rotor_loss.OFF ... LANDED)
D_RL_LOST = 35   # the lost rotor, 1-4 (0: none)
D_RL_SHARE = 36  # each rotor's missing torque share, the total-loss detector's statistic, 4
D_RL_AXIS = 40   # relaxed hover: the wanted primary axis seen from the body (3) and the thrust sum (N)
ND = 44


class CoreState(NamedTuple):
    """The core's memory of N vehicles, passed whole to the kernels (which read it by CS_*)."""
    integ: np.ndarray      # (N, 4) SMC integrals
    v_est: np.ndarray      # (N, 6) observer velocity estimates
    e: np.ndarray          # (N, 6) observer error
    x_prev: np.ndarray     # (N, NX) last measured state
    w_prev: np.ndarray     # (N, 4) last rotor command
    started: np.ndarray    # (N,) bool
    f_filt: np.ndarray     # (N, 4) filtered loss estimate
    timers: np.ndarray     # (N, 4) time above threshold
    isolated: np.ndarray   # (N, 4) bool, latched
    fdi: np.ndarray        # (N, NFDI) [detected, t_detect, airborne time] (fdi.py)
    det: np.ndarray        # (N, NDET) the residual detector's filters and baselines (fdi.py R_*)
    rl: np.ndarray         # (N, NRL) the total-loss detector and the recovery (rotor_loss.py RL_*)

    @classmethod
    def new(cls, n: int) -> "CoreState":
        return cls(np.zeros((n, 4)), np.zeros((n, 6)), np.zeros((n, 6)), np.zeros((n, NX)),
                   np.zeros((n, 4)), np.zeros(n, dtype=np.bool_), np.zeros((n, 4)),
                   np.zeros((n, 4)), np.zeros((n, 4), dtype=np.bool_), np.zeros((n, NFDI)),
                   np.zeros((n, NDET)), np.zeros((n, NRL)))

    def copy(self) -> "CoreState":
        return CoreState(*(a.copy() for a in self))


# Position of each array in a CoreState. A kernel reads them as cs[CS_INTEG], ..., never as
# cs.integ or by unpacking: in a prange body numba dropped writes made through those (jit.py).
(CS_INTEG, CS_V_EST, CS_E, CS_X_PREV, CS_W_PREV, CS_STARTED, CS_F_FILT, CS_TIMERS, CS_ISOLATED,
 CS_FDI, CS_DET, CS_RL) = map(CoreState._fields.index, ("integ", "v_est", "e", "x_prev", "w_prev", "started",
                                                        "f_filt", "timers", "isolated", "fdi", "det", "rl"))


class FdiOutputs(NamedTuple):
    """What a vehicle's FDI says: a detector plug-in's while it flies, else the bundled one's."""
    detected: bool
    t_detect: float        # s (NaN: nothing detected)
    isolated: np.ndarray   # (4,) bool
    estimate: np.ndarray   # (4,) each motor's loss estimate
    plugged: bool          # the plug-in's


def fdi_outputs(cs: CoreState, i: int) -> FdiOutputs:
    det = cs.det[i]
    if det[R_EXT] > 0.0:
        iso = det[R_EXT_ISO:R_EXT_ISO + 4] > 0.0
        return FdiOutputs(bool(iso.any()), float(det[R_EXT_T]) if iso.any() else np.nan, iso,
                          det[R_EXT_LOSS:R_EXT_LOSS + 4].copy(), True)
    detected = bool(cs.fdi[i, DETECTED] > 0.5)
    return FdiOutputs(detected, float(cs.fdi[i, T_DETECT]) if detected else np.nan, cs.isolated[i].copy(),
                      cs.f_filt[i].copy(), False)


@kernel
def scratch():
    """Work arrays of one vehicle's period (allocated once per caller, not per period)."""
    return (np.ones(4), np.empty(NX), np.empty(NX), np.empty(6), np.empty(4), np.empty(4),
            np.empty(4), np.empty(4), np.empty(4), np.empty(4), np.empty(3), np.empty(3), np.zeros(4))


@kernel
def detect(i, x, acc, inj, t, dt, cp, af, poly, cs, ones, f_raw, f_app):
    """The bundled detector's period for vehicle i (cp[FDI_METHOD]): the loss estimate, detection
    and isolation in cs, the loss the reconfiguration may use in f_app. Its inputs: the measured
    state x, the specific force acc, the observer's injection inj and the command the rotors
    followed over the period (cs's last command)."""
    w_prev = cs[CS_W_PREV]
    isolated = cs[CS_ISOLATED]
    det = cs[CS_DET]
    method = cp[FDI_METHOD]
    if method == RESIDUAL:
        loss_by_residual(x, acc, w_prev[i], isolated[i], det[i], cp, af, dt, ones, f_raw)
    elif method == 1.0:
        loss_by_polynomial(inj, poly, f_raw)
    else:
        loss_by_inversion(inj, x, w_prev[i], af, f_raw)
    fdi_update(f_raw, cs[CS_F_FILT][i], cs[CS_TIMERS][i], isolated[i], cs[CS_FDI][i], x, cp, dt, t, f_app, det[i])
    timers = cs[CS_TIMERS]
    for j in range(4):
        det[i, R_SMAX + j] = max(det[i, R_SMAX + j], timers[i, j])


@kernel
def rotor_loss_period(i, x, t, dt, cp, af, scale, cs, w, rld, smc_out):
    """The total-loss detector's period of vehicle i and, once a rotor is lost, the relaxed
    hover's commands in w (rld: its diagnostics; smc_out, the SMC's u, s, f_app and desired
    attitude, as it leaves them: zero, the lost rotor's loss 1). Returns whether it flies."""
    rl = cs[CS_RL]
    recovery = int(cp[RL_MODE])
    if recovery > 0:
        airborne = cs[CS_FDI][i, AIRBORNE_S] >= cp[FDI_DELAY]
        k = total_loss_update(x, cs[CS_W_PREV][i], airborne, t, dt,
                              (cp[RL_THR], cp[RL_WIN], cp[RL_PERSIST], cp[FDI_MTAU]), af, rl[i])
        if k >= 0:
            declare(k, x, t, cp[RL_RHO], af, rl[i])
    if rl[i, RL_PHASE] == OFF:
        return False
    # what the FDI says from now: that rotor isolated, all lost
    lost = int(rl[i, RL_LOST])
    fdi = cs[CS_FDI]
    if fdi[i, DETECTED] == 0.0:
        fdi[i, DETECTED] = 1.0
        fdi[i, T_DETECT] = t
    cs[CS_ISOLATED][i, lost] = True
    cs[CS_F_FILT][i, lost] = 1.0
    relaxed_hover(x, recovery, (cp[RL_KP], cp[RL_KD], cp[RL_KN], cp[RL_KW]),
                  (cp[RL_TILT], cp[RL_HOLD], cp[RL_SPEED], cp[RL_DESCENT], dt), scale, af, rl[i], w, rld)
    u, s, f_app, att = smc_out
    for j in range(4):
        u[j] = 0.0
        s[j] = 0.0
        f_app[j] = 1.0 if j == lost else 0.0
    att[0] = att[1] = att[2] = 0.0
    return True


@kernel
def core_vehicle(i, x, acc, ref, t, dt, cp, af, poly, cs, W_out, diag, scr):
    """One period of vehicle i: measured state x (NX), specific force acc (3: world ENU, the
    estimator's bias-corrected accelerometer; NaN on the exact state) and reference ref (NREF)
    in, W_out[i] out. cs is the batch's CoreState (N, ...); cp is this vehicle's configuration
    vector."""
    integ = cs[CS_INTEG]
    v_est = cs[CS_V_EST]
    e = cs[CS_E]
    x_prev = cs[CS_X_PREV]
    w_prev = cs[CS_W_PREV]
    started = cs[CS_STARTED]
    f_filt = cs[CS_F_FILT]
    det = cs[CS_DET]
    ones, a0, a1, inj, f_raw, f_app, gains, u, s, w, zref, att, rld = scr
    mode = int(cp[RECONF])
    # 1. observer
    if started[i]:
        observer_update(x_prev[i], x, w_prev[i], v_est[i], e[i], cp, af, dt, ones, a0, a1, inj)
    else:
        for j in range(6):
            v_est[i, j] = x[VEL[j]]
            e[i, j] = 0.0
        started[i] = True
    injection(e[i], cp, inj)
    # 2. FDI: the bundled detector always runs (a plug-in that fails falls back on it, warm)
    detect(i, x, acc, inj, t, dt, cp, af, poly, cs, ones, f_raw, f_app)
    plugged = det[i, R_EXT] > 0.0
    if plugged:
        for j in range(4):
            f_app[j] = min(max(det[i, R_EXT_LOSS + j], 0.0), cp[FMAX]) if det[i, R_EXT_ISO + j] > 0.0 else 0.0
        scale = det[i, R_EXT_SCALE]
    else:
        scale = det[i, R_ADAPT] if cp[FDI_METHOD] == RESIDUAL else 0.0
    # 2b. a rotor lost altogether (rotor_loss.py), unless the recovery is off
    if not rotor_loss_period(i, x, t, dt, cp, af, scale, cs, w, rld, (u, s, f_app, att)):
        # 3. control
        phi_d, theta_d, psi_d = desired_attitude(x, ref, cp, af)
        att[0] = phi_d
        att[1] = theta_d
        att[2] = psi_d
        zref[0] = ref[REF_Z]
        zref[1] = ref[REF_VZ]
        zref[2] = ref[REF_AZ]
        # Integrators frozen while resting on the ground with nowhere to go.
        integrate = x[X_Z] > 0.02 or ref[REF_Z] > 0.02
        smc_controls(x, zref, att, integ[i], cp, af, dt, integrate, u, s)
        motor_gains(f_app, mode, gains)
        if scale > 0.0:                        # the thrust scale adapted to (fdi.py)
            for j in range(4):
                gains[j] /= scale
        allocate(u, gains, af, w)
    for j in range(4):
        W_out[i, j] = w[j]
        w_prev[i, j] = w[j]
        diag[i, D_U + j] = u[j]
        diag[i, D_FRAW + j] = f_raw[j]
        diag[i, D_FAPP + j] = f_app[j]
        diag[i, D_S + j] = s[j]
        diag[i, D_FFILT + j] = det[i, R_EXT_LOSS + j] if plugged else f_filt[i, j]
        diag[i, D_STAT + j] = det[i, R_SMAX + j]
    diag[i, D_SCALE] = det[i, R_SCALE] if cp[FDI_METHOD] == RESIDUAL else np.nan
    rl = cs[CS_RL]
    diag[i, D_RL_PHASE] = rl[i, RL_PHASE]
    diag[i, D_RL_LOST] = rl[i, RL_LOST] + 1.0 if rl[i, RL_PHASE] != OFF else 0.0
    for j in range(4):
        diag[i, D_RL_SHARE + j] = rl[i, RL_SHARE + j]
        diag[i, D_RL_AXIS + j] = rld[j]
    for j in range(3):
        det[i, R_ACC + j] = acc[j]
    for j in range(3):
        diag[i, D_ATT + j] = att[j]
    for j in range(6):
        diag[i, D_INJ + j] = inj[j]
    for j in range(NX):
        x_prev[i, j] = x[j]


@vehicle_loop
def _core_step(X, ACC, REF, t, dt, CP, af, poly, cs, W_out, diag):
    scr = scratch()
    for i in range(X.shape[0]):            # each vehicle its own gains and settings
        core_vehicle(i, X[i], ACC[i], REF[i], t, dt, CP[i], af, poly, cs, W_out, diag, scr)


@vehicle_loop
def _detect_step(X, ACC, INJ, t, dt, CP, af, poly, cs):
    ones, f_raw, f_app = np.ones(4), np.empty(4), np.empty(4)
    for i in range(X.shape[0]):
        detect(i, X[i], ACC[i], INJ[i], t, dt, CP[i], af, poly, cs, ones, f_raw, f_app)


class FlightCore:
    """The AFTC core for N vehicles of one airframe model: one configuration for all, or
    one per vehicle (`FlightCore.batch`), e.g. the herd of a gain tuner."""

    def __init__(self, config: CoreConfig, airframe: Airframe, dt: float):
        self.config = config
        self.airframe = airframe
        self.dt = float(dt)
        self.CP = config.vector()[None, :]          # (1, NCP): broadcast to every vehicle
        self.af = airframe.vector()
        self.poly = config.poly_matrix()
        self._state: CoreState | None = None        # the last state stepped, and its arrays
        self._arrays: tuple = ()

    @classmethod
    def batch(cls, configs, airframe: Airframe, dt: float) -> "FlightCore":
        """Vehicle i flies configs[i]. The polynomial map (if used) is configs[0]'s."""
        configs = list(configs)
        if not configs:
            raise ValueError("a batch needs at least one configuration")
        core = cls(configs[0], airframe, dt)
        core.CP = np.array([c.vector() for c in configs])
        return core

    def _cp_for(self, n: int) -> np.ndarray:
        if self.CP.shape[0] == n:
            return self.CP
        if self.CP.shape[0] == 1:
            self.CP = np.repeat(self.CP, n, axis=0)
            return self.CP
        raise ValueError(f"{self.CP.shape[0]} configurations for {n} vehicles")

    def step(self, state: CoreState, X: np.ndarray, ACC: np.ndarray, REF: np.ndarray, t: float,
             W_out: np.ndarray, diag: np.ndarray) -> None:
        """One period of every vehicle: X (N, NX) measured states, ACC (N, 3) specific forces
        (world; NaN rows on the exact state), REF (N, NREF) references."""
        # A plain tuple of the arrays: numba types one in C, a NamedTuple in Python (~2 µs a call);
        # made once per state (tuple() costs ~0.2 µs, a tenth of a period's dispatch)
        if state is not self._state:
            self._state, self._arrays = state, tuple(state)
        _core_step(X, ACC, REF, float(t), self.dt, self._cp_for(X.shape[0]), self.af, self.poly,
                   self._arrays, W_out, diag)

    def detect(self, state: CoreState, X: np.ndarray, ACC: np.ndarray, INJ: np.ndarray, W_applied: np.ndarray,
               t: float) -> None:
        """The bundled detector's period alone (fdi_plugin.BundledDetector): X, ACC as `step`
        takes them, INJ (N, 6) the observer's injection, W_applied (N, 4) the commands the rotors
        followed over the period; the estimates, detection and isolation in state."""
        state.w_prev[:] = W_applied
        if state is not self._state:
            self._state, self._arrays = state, tuple(state)
        _detect_step(X, ACC, INJ, float(t), self.dt, self._cp_for(X.shape[0]), self.af, self.poly, self._arrays)
