"""Named indices of the state estimator's vectors (firmware_py/core/estimator.py).

Every vector the error-state EKF keeps or returns is read by these names; numba freezes the
module-level integers into the compiled code, so a named index costs nothing in a kernel.
World ENU (x east, y north, z up), body FLU, SI units, as the rest of the core.
"""

# Nominal state (NNOM): quaternion body FLU -> world ENU (Hamilton, scalar first), velocity and
# position in ENU (position relative to home), gyro bias (rad/s, body), accelerometer bias
# (m/s², body), barometer offset (m: baro altitude = z + offset).
N_QW, N_QX, N_QY, N_QZ = 0, 1, 2, 3
N_VX, N_VY, N_VZ = 4, 5, 6
N_PX, N_PY, N_PZ = 7, 8, 9
N_BGX, N_BGY, N_BGZ = 10, 11, 12
N_BAX, N_BAY, N_BAZ = 13, 14, 15
N_BARO = 16
NNOM = 17
N_Q, N_V, N_P, N_BG, N_BA = N_QW, N_VX, N_PX, N_BGX, N_BAX      # first index of each block

# Error state (NE), the covariance's rows and columns: attitude error as a rotation vector in
# the world frame (R_true = Exp(dθ) R), then dv, dp, gyro bias, accel bias, baro offset.
E_THX, E_THY, E_THZ = 0, 1, 2
E_VX, E_VY, E_VZ = 3, 4, 5
E_PX, E_PY, E_PZ = 6, 7, 8
E_BGX, E_BGY, E_BGZ = 9, 10, 11
E_BAX, E_BAY, E_BAZ = 12, 13, 14
E_BARO = 15
NE = 16
E_TH, E_V, E_P, E_BG, E_BA = E_THX, E_VX, E_PX, E_BGX, E_BAX      # first index of each 3-block

# One row of the history ring (the delayed horizon): the time and the nominal p, v, q after an
# IMU step. NHIST rows: 128 IMU periods, 256 ms at 500 Hz (EKF_*_DELAY at most 0.25 s).
H_T = 0
H_PX, H_PY, H_PZ = 1, 2, 3
H_VX, H_VY, H_VZ = 4, 5, 6
H_QW, H_QX, H_QY, H_QZ = 7, 8, 9, 10
NH = 11
NHIST = 128

# Status vector (NS): times (s), flags (0/1), counters, test ratios, the last IMU step.
(S_T_IMU, S_T_GPS, S_T_BARO, S_T_MAG,                 # last accepted sample of each sensor
 S_T_GPS_FUSED, S_T_GPS_RUN, S_T_START,               # last GPS fused, start of the fused run, first IMU
 S_HEAD, S_COUNT,                                     # history ring: newest row, rows filled
 S_ALIGNED, S_POS_INIT, S_BARO_INIT,
 S_ACC_SUM_X, S_ACC_SUM_Y, S_ACC_SUM_Z, S_ACC_N,      # accelerometer mean before alignment
 S_WX, S_WY, S_WZ,                                    # last body rate, gyro - bias (rad/s)
 S_AWX, S_AWY, S_AWZ,                                 # last specific force rotated to ENU (m/s²)
 S_REJ_GPS_POS, S_REJ_GPS_VEL, S_REJ_BARO, S_REJ_MAG,  # measurements refused by the gates
 S_BAD_IMU, S_BAD_GPS, S_BAD_BARO, S_BAD_MAG,          # NaN, inf or absurd samples refused
 S_BACK_IMU, S_BACK_GPS, S_BACK_BARO, S_BACK_MAG,      # samples whose time went backwards
 S_GPS_RESETS, S_COV_RESETS, S_HIST_SHORT,             # resets to GPS, covariance resets, delays beyond the ring
 S_TR_GPS_VEL, S_TR_GPS_POS_H, S_TR_GPS_POS_V, S_TR_BARO, S_TR_MAG,   # last test ratios
 S_FAULTS,                                            # fault word (F_* bits)
 S_TRF_GPS_VEL, S_TRF_GPS_POS_H, S_TRF_GPS_POS_V, S_TRF_BARO, S_TRF_MAG,   # low-passed test ratios
 S_LEVEL) = range(49)     # the level calibration on the ground: 0 not done, 1 fused, -1 refused (not level)
NS = 49
TR_FILTER = 0.1            # each sample moves a low-passed test ratio this share of the way

# Fault word bits (S_FAULTS), each set or cleared by the sensor's last sample.
F_NOT_ALIGNED = 1          # no attitude yet (waits for an accelerometer and a magnetometer sample)
F_BAD_IMU = 2              # last IMU sample NaN, inf or absurd: not used
F_GPS_POS_REJECT = 4       # last GPS position failed its gate
F_GPS_VEL_REJECT = 8       # last GPS velocity failed its gate
F_BARO_REJECT = 16
F_MAG_REJECT = 32
F_DEAD_RECKONING = 64      # no GPS fused for DEAD_RECKONING_S: coasting on the IMU
F_AIDING_TIMEOUT = 128     # no GPS fused for EKF_NOAID_TOUT: the failsafe's flag
F_TIME_BACKWARDS = 256     # a sample came with a time before its sensor's last one (ignored)
F_BAD_INPUT = 512          # last GPS, baro or magnetometer sample NaN, inf or absurd (ignored)
F_GPS_RESET = 1024         # last GPS fix reset position and velocity (first fix, or after a timeout)
F_COV_RESET = 2048         # the covariance went non-finite or negative and was re-initialised
F_HIST_SHORT = 4096        # a measurement older than the history ring: fused at the oldest row
DEAD_RECKONING_S = 1.0

# Reason bits of `converged` (0: converged).
R_NOT_ALIGNED = 1
R_NO_GPS = 2               # GPS not fused continuously for EKF_CONV_GPS_T
R_TILT_STD = 4             # roll/pitch std above EKF_CONV_ATT
R_YAW_STD = 8              # yaw std above EKF_CONV_YAW
R_VEL_STD = 16             # horizontal velocity std above EKF_CONV_VEL
R_POS_STD = 32             # horizontal position std above EKF_CONV_POS
R_TEST_RATIO = 64          # a low-passed test ratio at or above EKF_CONV_RATIO
R_AIDING_TIMEOUT = 128
REASONS = ((R_NOT_ALIGNED, "not aligned (no accelerometer and magnetometer sample yet)"),
           (R_NO_GPS, "GPS not fused long enough"),
           (R_TILT_STD, "roll/pitch std too large"),
           (R_YAW_STD, "yaw std too large"),
           (R_VEL_STD, "horizontal velocity std too large"),
           (R_POS_STD, "horizontal position std too large"),
           (R_TEST_RATIO, "a low-passed innovation test ratio is too large"),
           (R_AIDING_TIMEOUT, "no GPS fused for EKF_NOAID_TOUT"))

# ESTIMATOR_STATUS (MAVLink common.xml, message 230) as the estimator fills it (NST).
(ST_FLAGS, ST_VEL_RATIO, ST_POS_HORIZ_RATIO, ST_POS_VERT_RATIO, ST_MAG_RATIO, ST_HAGL_RATIO,
 ST_TAS_RATIO, ST_POS_HORIZ_ACCURACY, ST_POS_VERT_ACCURACY) = range(9)
NST = 9
# ESTIMATOR_STATUS_FLAGS bits the estimator sets (no terrain, no airspeed: AGL and TAS stay 0).
EST_ATTITUDE = 1
EST_VELOCITY_HORIZ = 2
EST_VELOCITY_VERT = 4
EST_POS_HORIZ_REL = 8
EST_POS_HORIZ_ABS = 16
EST_POS_VERT_ABS = 32
EST_CONST_POS_MODE = 128
EST_PRED_POS_HORIZ_REL = 256
EST_PRED_POS_HORIZ_ABS = 512
EST_GPS_GLITCH = 1024
EST_ACCEL_ERROR = 2048

# Configuration vector (NEC), built by EstimatorConfig.vector() (estimator_config.py).
(EC_GYR_NOISE, EC_ACC_NOISE, EC_GYR_B_NOISE, EC_ACC_B_NOISE, EC_BARO_B_NOISE,
 EC_GPS_DELAY, EC_GPS_P_NOISE, EC_GPS_V_NOISE, EC_GPS_P_GATE, EC_GPS_V_GATE,
 EC_BARO_NOISE, EC_BARO_GATE, EC_BARO_DELAY,
 EC_HEAD_NOISE, EC_HDG_GATE, EC_MAG_DELAY, EC_MAG_DECL,
 EC_NOAID_TOUT, EC_INIT_ATT, EC_INIT_VEL, EC_INIT_POS, EC_GBIAS_INIT, EC_ABIAS_INIT,
 EC_CONV_ATT, EC_CONV_YAW, EC_CONV_VEL, EC_CONV_POS, EC_CONV_GPS_T, EC_CONV_RATIO,
 EC_GYR_MAX, EC_ACC_MAX, EC_DT_MAX, EC_GPS_HGT, EC_LEVEL_STD) = range(34)
NEC = 34
# The level calibration's gate (stds of its innovation, roll and pitch each): a pad tilted
# beyond ~3.4° (3 x the tilt std that EKF_ABIAS_INIT leaves at rest) is refused, since taking
# it as level would make the tilt error the slope rather than the accelerometer's b/g.
LEVEL_GATE = 3.0

# What a fusion call returns: bits of what it did (>= 0), or why it ignored the sample (< 0).
DID_POS = 1                # GPS position (or the baro altitude, the heading) fused
DID_VEL = 2                # GPS velocity fused
DID_RESET = 4              # state reset to the measurement (first GPS fix, GPS after a timeout,
                           #   the baro offset's first sample, the alignment by the magnetometer)
IGNORED_BAD = -1           # NaN, inf or absurd: counted, state untouched
IGNORED_BACKWARDS = -2     # time not after the sensor's last sample: counted, state untouched
IGNORED_NOT_ALIGNED = -3   # no attitude yet
