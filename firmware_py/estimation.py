"""The autopilot's state from its sensors: the EKF (core/estimator.py) fed as PX4 feeds EKF2.

Every IMU sample (HIL_SENSOR, each control period) predicts; the magnetometer and the
barometer are fused when HIL_SENSOR's fields_updated says they are fresh; a GPS fix
(HIL_GPS) is queued when it arrives and fused at the next IMU sample, the estimator taking
EKF_GPS_DELAY off its time. The controller then flies on the estimate, its yaw continued
so it never jumps by 2 pi. Nothing here ever sees the plant's truth.

Until the estimator has aligned (its first magnetometer sample) there is no state; until it
has converged (`ready`) the vehicle refuses to arm with the estimator's reason and, in
lockstep, asks the plant to keep its clock running on the ground (`settling`), so that the
flight starts at a simulated time the sensors alone decide.
"""
from __future__ import annotations

import math

import numpy as np

from firmware_py.core import estimator_state
from firmware_py.core.estimator import Estimator
from firmware_py.core.estimator_config import EstimatorConfig
from firmware_py.core.state import X_PSI
from firmware_py.frames import wrap_pi
from firmware_py.mavlink.hil_sensors import FIELDS_MAG, FIELDS_PRESSURE_ALT


class StateEstimation:
    def __init__(self, config: EstimatorConfig):
        self.ekf = Estimator(config)
        self._gps: list[tuple] = []
        self.x: np.ndarray | None = None

    def gps(self, pos_enu, vel_enu, eph_m: float, epv_m: float) -> None:
        """A fix that has just arrived (HIL_GPS), fused with the next IMU sample."""
        self._gps.append((pos_enu, vel_enu, eph_m if math.isfinite(eph_m) else 1.0,
                          epv_m if math.isfinite(epv_m) else 1.0, 0.0))

    def step(self, t: float, gyro, accel, mag, pressure_alt_m: float, fields: int,
             at_rest: bool = False) -> np.ndarray | None:
        """One IMU sample at t (s): the state estimate (NX), or None before alignment. One
        compiled call (Estimator.step) unless more than one GPS fix came in the period, or
        the level calibration is due: at_rest (disarmed on the ground) when the estimate has
        first converged, once (EKF_LEVEL_STD; the batch simulator's `_level` at the same
        period)."""
        ekf, fixes = self.ekf, self._gps
        self._gps = []
        ekf.step(t, gyro, accel, mag if fields & FIELDS_MAG == FIELDS_MAG else None,
                 pressure_alt_m if fields & FIELDS_PRESSURE_ALT else None, fixes[0] if fixes else None)
        for fix in fixes[1:]:
            ekf.fuse_gps(t, *fix)
        if at_rest and ekf.why == 0 and ekf.levelled == 0 and ekf.config.level_std > 0.0:
            ekf.level()
        if not ekf.aligned:
            return None
        x = ekf.last_x if ekf.why >= 0 else ekf.x()
        if self.x is not None:                    # yaw continued from the last estimate
            x[X_PSI] = self.x[X_PSI] + wrap_pi(x[X_PSI] - self.x[X_PSI])
        self.x = x
        return x

    def ready(self) -> tuple[bool, str]:
        """(True, '') when the estimate is fit to fly on, else (False, why): the pre-arm check."""
        if not self.ekf.aligned:
            return False, "estimator not aligned (no magnetometer sample yet)"
        return self.ekf.converged()

    @property
    def settling(self) -> bool:
        return not self.ready()[0]

    def status(self) -> dict:
        """ESTIMATOR_STATUS's fields (but time_usec)."""
        return self.ekf.estimator_status()

    @property
    def specific_force(self) -> np.ndarray:
        """The last IMU sample's specific force, bias-corrected, in the world frame (ENU,
        m/s^2): what the residual fault detector measures thrust with."""
        st = self.ekf.state.st[0]
        return st[estimator_state.S_AWX:estimator_state.S_AWX + 3]

    @property
    def t_gps_fused(self) -> float:
        """The estimator's time of the last GPS fix it fused (NaN never): the GPS failsafe's
        input every control period (health_inputs has it too, in a dict)."""
        return float(self.ekf.state.st[0, estimator_state.S_T_GPS_FUSED])

    def health_inputs(self) -> dict[str, float]:
        """What the health bits and the GPS failsafe read (firmware_py/health.py), on the
        estimator's clock: the last *accepted* sample of each sensor (t_imu, t_gps, t_baro,
        t_mag; NaN never), the last GPS fused (t_gps_fused, NaN never) and the low-passed
        test ratios (trf_*, what the convergence check reads)."""
        s = estimator_state
        st = self.ekf.state.st[0]
        return {"t_imu": float(st[s.S_T_IMU]), "t_gps": float(st[s.S_T_GPS]), "t_baro": float(st[s.S_T_BARO]),
                "t_mag": float(st[s.S_T_MAG]), "t_gps_fused": self.t_gps_fused,
                "trf_gps_vel": float(st[s.S_TRF_GPS_VEL]), "trf_gps_pos_horiz": float(st[s.S_TRF_GPS_POS_H]),
                "trf_gps_pos_vert": float(st[s.S_TRF_GPS_POS_V]), "trf_baro": float(st[s.S_TRF_BARO]),
                "trf_mag": float(st[s.S_TRF_MAG])}
