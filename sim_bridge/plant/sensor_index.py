"""Named indices of the sensor kernel's vectors (sensors.py): coefficients, state, output.

A group of three (x, y, z) starts at its name: `ST_GYRO_B + k`, k = 0, 1, 2. Numba freezes
these module-level integers into the compiled code, so a named index costs nothing.

Bits of HIL_SENSOR.fields_updated as PX4's Gazebo bridge sets them (MAVLink's
HIL_SENSOR_UPDATED_FLAGS): accel 0x7, gyro 0x38, mag 0x1C0, baro 0x1A00 (abs pressure 0x200,
pressure altitude 0x800, temperature 0x1000; differential pressure 0x400 is never set),
declared once with the HIL codec (firmware_py/mavlink/hil_sensors.py).
"""
from firmware_py.mavlink.hil_sensors import (FIELDS_ABS_PRESSURE, FIELDS_ACCEL, FIELDS_BARO,  # noqa: F401
                                             FIELDS_GYRO, FIELDS_IMU, FIELDS_MAG, FIELDS_PRESSURE_ALT,
                                             FIELDS_TEMPERATURE)

# ---- coefficients (one vector per parameter set and IMU period; sensors.coefficients) ----
(C_GYRO_STD, C_GYRO_PHI, C_GYRO_WALK, C_GYRO_TURN_ON,
 C_ACC_STD, C_ACC_PHI, C_ACC_WALK, C_ACC_TURN_ON,
 C_MAG_STD, C_MAG_PHI, C_MAG_WALK, C_MAG_E, C_MAG_N, C_MAG_U,
 C_BARO_STD, C_BARO_DRIFT, C_HOME_ALT,
 C_GPS_STD_H, C_GPS_STD_V, C_GPS_VSTD_H, C_GPS_VSTD_V,
 C_GPS_PHI, C_GPS_WALK_H, C_GPS_WALK_V, C_GPS_DRIFT_H, C_GPS_DRIFT_V,
 C_MAG_PERIOD, C_BARO_PERIOD, C_GPS_PERIOD, C_GPS_LATENCY,
 C_GPS_EPH, C_GPS_EPV) = range(32)            # the last two: the accuracy a fix reports (m)
NCOEF = 32

# ---- state (one vector per vehicle) ----
ST_GYRO_B = 0          # gyro bias (Gauss-Markov, starts at 0), rad/s (3)
ST_ACC_B = 3           # accelerometer bias (Gauss-Markov, starts at 0), m/s^2 (3)
ST_MAG_B = 6           # magnetometer bias, gauss (3)
ST_GPS_B = 9           # GPS position error, correlated part, m ENU (3)
ST_BARO_DRIFT = 12     # barometer drift, Pa
ST_NEXT_MAG = 13       # next sample times, µs (whole numbers held in float64)
ST_NEXT_BARO = 14
ST_NEXT_GPS = 15
ST_GYRO_T0 = 16        # gyro turn-on bias, constant, rad/s (3)
ST_ACC_T0 = 19         # accelerometer turn-on bias, constant, m/s^2 (3)
ST_GQ_HEAD = 22        # GPS latency queue: index of the oldest pending fix
ST_GQ_COUNT = 23       # number of pending fixes
ST_GQ = 24             # GQ_LEN fixes of GQ_ROW values: t (µs), position ENU (3), velocity ENU (3)
GQ_LEN = 4
GQ_ROW = 7
GQ_T, GQ_POS, GQ_VEL = 0, 1, 4
ST_IMU_T = ST_GQ + GQ_LEN * GQ_ROW   # the last IMU sample's time, µs (-1: none yet)
ST_IMU_R = ST_IMU_T + 1              # its attitude, body -> world, row-major (9): the gyro's mean rate
NST = ST_IMU_R + 9
MEAN_RATE_MAX_DT_US = 100_000        # a longer gap between IMU samples: the state's rates, not a mean

# ---- output (one vector per vehicle; mag and baro hold their last sample between samples) ----
O_GYRO = 0             # rad/s, body FLU (3)
O_ACC = 3              # specific force, m/s^2, body FLU (3)
O_MAG = 6              # gauss, body FLU (3)
O_PRESS_HPA = 9        # absolute pressure, hPa
O_PALT_M = 10          # pressure altitude (ISA), m
O_TEMP_C = 11          # temperature, deg C
O_FIELDS = 12          # fields_updated of this step (HIL_SENSOR bits above)
O_GPS_DUE = 13         # 1.0 if a GPS fix is delivered this step
O_GPS_T = 14           # that fix's time of validity, µs
O_GPS_POS = 15         # its position, m ENU from home (3)
O_GPS_VEL = 18         # its velocity, m/s ENU (3)
NOUT = 21

# Standard normals a step consumes at most (IMU 12, mag 6, baro 1, GPS 9) and at start (9).
N_IMU, N_MAG, N_BARO, N_GPS, N_INIT = 12, 6, 1, 9, 9
MAX_NORMALS_PER_STEP = N_IMU + N_MAG + N_BARO + N_GPS
