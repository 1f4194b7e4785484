"""Configuration of the state estimator (estimator.py): noises, gates, delays, thresholds.

A frozen dataclass whose defaults are the EKF_* parameters' (parameters.toml), packed into one
float64 vector (EC_* indices, estimator_state.py) for the compiled kernels.

Process noises are spectral densities. The plant simulates PX4 Gazebo's IMU (gyro 3.39e-4
rad/s/√Hz, gyro bias walk 3.88e-5 rad/s²/√Hz, accel 4e-3 m/s²/√Hz, accel bias walk 6e-3
m/s³/√Hz); the filter's defaults inflate them as EKF2's do (docs/estimator.md, Parameters):
gyro and accel noise x2.5, gyro bias walk x2.6 (EKF2's own default at its 100 Hz rate), accel
bias walk x1.
"""
from __future__ import annotations

from dataclasses import dataclass, fields, replace

import numpy as np

from firmware_py.core import estimator_state as es

# The plant's sensor densities the defaults are inflated from (docs/estimator.md).
GAZEBO_GYR_NOISE = 3.39e-4
GAZEBO_GYR_B_NOISE = 3.88e-5
GAZEBO_ACC_NOISE = 4.0e-3
GAZEBO_ACC_B_NOISE = 6.0e-3


@dataclass(frozen=True)
class EstimatorConfig:
    gyr_noise: float = 8.5e-4           # rad/s/√Hz, gyro white noise (2.5 x Gazebo's)
    acc_noise: float = 1.0e-2           # m/s²/√Hz, accelerometer white noise (2.5 x)
    gyr_b_noise: float = 1.0e-4         # rad/s²/√Hz, gyro bias random walk (2.6 x)
    acc_b_noise: float = 6.0e-3         # m/s³/√Hz, accel bias random walk (1 x)
    baro_b_noise: float = 0.02          # m/s/√Hz, barometer offset random walk
    gps_delay_s: float = 0.12           # GPS latency: the fix describes this long ago
    gps_p_noise: float = 0.5            # m, lower bound of the GPS position std (eph, epv)
    gps_v_noise: float = 0.3            # m/s, lower bound of the GPS velocity std (s_acc)
    gps_p_gate: float = 5.0             # innovation gate, in standard deviations
    gps_v_gate: float = 5.0
    baro_noise: float = 0.08            # m, barometer altitude std (~1 Pa)
    baro_gate: float = 5.0
    baro_delay_s: float = 0.0
    head_noise: float = 0.05            # rad, magnetic heading std
    hdg_gate: float = 2.6
    mag_delay_s: float = 0.0
    mag_decl: float = 0.05585           # rad, declination at the default home (3.2 deg E; PX4 looks it up in its WMM table)
    noaid_tout_s: float = 5.0           # no GPS fused this long: the aiding-timeout flag, reset on return
    init_att: float = 0.1               # rad, initial roll/pitch std after alignment (yaw: 2x)
    init_vel: float = 0.5               # m/s, initial velocity std
    init_pos: float = 1.0               # m, initial position std
    gbias_init: float = 0.1             # rad/s, initial gyro bias std
    abias_init: float = 0.2             # m/s², initial accel bias std
    conv_att: float = 0.05              # rad, roll/pitch std below which the attitude has converged
                                        #   (at rest tilt and accel bias share a direction: ~1° is the floor)
    conv_yaw: float = 0.05              # rad, yaw std
    conv_vel: float = 0.3               # m/s, horizontal velocity std
    conv_pos: float = 1.0               # m, horizontal position std
    conv_gps_t: float = 5.0             # s of continuous GPS fusion
    conv_ratio: float = 1.0             # every last test ratio below this
    gyr_max: float = 35.0               # rad/s, a larger gyro sample is absurd (2000 °/s)
    acc_max: float = 160.0              # m/s², a larger specific force is absurd (16 g)
    dt_max: float = 0.05                # s, the longest IMU step integrated (longer: clamped)
    gps_hgt: float = 1.0                # 1: GPS height fused; 0: the barometer is the height reference
                                        #   (EKF2_HGT_REF baro): z starts at 0 and GPS gives vertical speed only
    level_std: float = 0.005            # rad, how level the ground the vehicle rests on is: roll and pitch fused
                                        #   as 0 with this std once, at rest before the first take-off (0: off)

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if not np.isfinite(v):
                raise ValueError(f"estimator config: {f.name} is not finite")
            if v < 0.0 and f.name != "mag_decl":
                raise ValueError(f"estimator config: {f.name} must be >= 0")
        for name in ("gps_delay_s", "baro_delay_s", "mag_delay_s"):
            if getattr(self, name) > 0.25:
                raise ValueError(f"estimator config: {name} beyond the history ring (0.25 s)")

    def with_(self, **changes) -> "EstimatorConfig":
        return replace(self, **changes)

    def vector(self) -> np.ndarray:
        v = np.zeros(es.NEC)
        v[es.EC_GYR_NOISE] = self.gyr_noise
        v[es.EC_ACC_NOISE] = self.acc_noise
        v[es.EC_GYR_B_NOISE] = self.gyr_b_noise
        v[es.EC_ACC_B_NOISE] = self.acc_b_noise
        v[es.EC_BARO_B_NOISE] = self.baro_b_noise
        v[es.EC_GPS_DELAY] = self.gps_delay_s
        v[es.EC_GPS_P_NOISE] = self.gps_p_noise
        v[es.EC_GPS_V_NOISE] = self.gps_v_noise
        v[es.EC_GPS_P_GATE] = self.gps_p_gate
        v[es.EC_GPS_V_GATE] = self.gps_v_gate
        v[es.EC_BARO_NOISE] = self.baro_noise
        v[es.EC_BARO_GATE] = self.baro_gate
        v[es.EC_BARO_DELAY] = self.baro_delay_s
        v[es.EC_HEAD_NOISE] = self.head_noise
        v[es.EC_HDG_GATE] = self.hdg_gate
        v[es.EC_MAG_DELAY] = self.mag_delay_s
        v[es.EC_MAG_DECL] = self.mag_decl
        v[es.EC_NOAID_TOUT] = self.noaid_tout_s
        v[es.EC_GPS_HGT] = self.gps_hgt
        v[es.EC_INIT_ATT] = self.init_att
        v[es.EC_INIT_VEL] = self.init_vel
        v[es.EC_INIT_POS] = self.init_pos
        v[es.EC_GBIAS_INIT] = self.gbias_init
        v[es.EC_ABIAS_INIT] = self.abias_init
        v[es.EC_CONV_ATT] = self.conv_att
        v[es.EC_CONV_YAW] = self.conv_yaw
        v[es.EC_CONV_VEL] = self.conv_vel
        v[es.EC_CONV_POS] = self.conv_pos
        v[es.EC_CONV_GPS_T] = self.conv_gps_t
        v[es.EC_CONV_RATIO] = self.conv_ratio
        v[es.EC_GYR_MAX] = self.gyr_max
        v[es.EC_ACC_MAX] = self.acc_max
        v[es.EC_DT_MAX] = self.dt_max
        v[es.EC_LEVEL_STD] = self.level_std
        return v
