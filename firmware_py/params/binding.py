"""Parameter values to and from the settings they set: CoreConfig (SMC_*, POS_*, SMO_*, FDI_*,
RECONF_*), NavSettings (MIS_*, NAV_*, RTL_*), FailsafeSettings (FS_*), EstimatorConfig (EKF_*).

Every name is written out in full, so grep finds where SMC_R_K goes. SMC channels are in
SmcGains order [z, phi, theta, psi]: Z, R, P, Y. The observer's tuples are [vx, vy, vz, p, q, r]:
*_VEL sets the first three, *_RATE the last three.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from firmware_py.core.config import FDI_METHODS, RECONFIG_MODES, ROTOR_LOSS_MODES, CoreConfig, SmcGains
from firmware_py.core.estimator_config import EstimatorConfig
from firmware_py.mavlink.params import ParamDef, Value

from .declarations import BY_NAME, PARAMS, decimal, unknown
from .settings import FailsafeAction, FailsafeSettings, NavSettings, PlantAction


def _uniform(values: Sequence[float], what: str) -> float:
    if len(set(values)) != 1:
        raise ValueError(f"{what} = {tuple(values)} cannot be represented: one parameter holds them all")
    return values[0]


def _gain_values(gains: SmcGains) -> dict[str, Value]:
    c, k, ki, phi, clamp = gains.c, gains.k, gains.ki, gains.phi, gains.integ_max
    return {"SMC_Z_C": c[0], "SMC_R_C": c[1], "SMC_P_C": c[2], "SMC_Y_C": c[3],
            "SMC_Z_K": k[0], "SMC_R_K": k[1], "SMC_P_K": k[2], "SMC_Y_K": k[3],
            "SMC_Z_KI": ki[0], "SMC_R_KI": ki[1], "SMC_P_KI": ki[2], "SMC_Y_KI": ki[3],
            "SMC_Z_PHI": phi[0], "SMC_R_PHI": phi[1], "SMC_P_PHI": phi[2], "SMC_Y_PHI": phi[3],
            "SMC_Z_IMAX": clamp[0], "SMC_R_IMAX": clamp[1], "SMC_P_IMAX": clamp[2], "SMC_Y_IMAX": clamp[3]}


def _core_values(config: CoreConfig) -> dict[str, Value]:
    """The parameters holding config, unchecked (ValueError if the table cannot hold it)."""
    if config.poly is not None:
        raise ValueError("poly (the polynomial calibration) cannot be represented: "
                         "it stays in CoreConfig, parameters give poly=None")
    out = _gain_values(config.gains)
    out |= {"POS_XY_KP": _uniform(config.kp[:2], "kp[x, y]"), "POS_Z_KP": config.kp[2],
            "POS_XY_KD": _uniform(config.kd[:2], "kd[x, y]"), "POS_Z_KD": config.kd[2],
            "POS_FF": int(config.feedforward), "POS_ANG_MAX": config.angle_max}
    out |= {"SMO_L_VEL": _uniform(config.obs_l[:3], "obs_l[vx, vy, vz]"),
            "SMO_L_RATE": _uniform(config.obs_l[3:], "obs_l[p, q, r]"),
            "SMO_K_VEL": _uniform(config.obs_k[:3], "obs_k[vx, vy, vz]"),
            "SMO_K_RATE": _uniform(config.obs_k[3:], "obs_k[p, q, r]"),
            "SMO_D_VEL": _uniform(config.obs_delta[:3], "obs_delta[vx, vy, vz]"),
            "SMO_D_RATE": _uniform(config.obs_delta[3:], "obs_delta[p, q, r]")}
    out |= {"FDI_THR": config.fdi_threshold, "FDI_PERSIST": config.fdi_persistence_s,
            "FDI_MIN_ALT": config.fdi_min_alt_m, "FDI_FILT": config.fdi_filter_s,
            "FDI_ARM_DELAY": config.fdi_arm_delay_s, "FDI_METHOD": FDI_METHODS.index(config.fdi_method),
            "FDI_MOTOR_TAU": config.fdi_motor_tau_s, "FDI_RES_FILT": config.fdi_residual_filter_s,
            "FDI_EXC_K": config.fdi_manoeuvre_band,
            "FDI_BASE_TAU": config.fdi_baseline_s,
            "FDI_CUSUM_K": config.fdi_cusum_drift, "FDI_CUSUM_H": config.fdi_cusum_h,
            "RECONF_MODE": RECONFIG_MODES.index(config.reconfig),
            "RECONF_MAX_LOSS": config.max_applied_loss}
    out |= {"RL_MODE": ROTOR_LOSS_MODES.index(config.rotor_loss), "RL_THR": config.rl_threshold,
            "RL_WIN": config.rl_window_s, "RL_PERSIST": config.rl_persistence_s, "RL_RHO": config.rl_opposite_ratio,
            "RL_POS_KP": config.rl_pos_kp, "RL_POS_KD": config.rl_pos_kd, "RL_AXIS_K": config.rl_axis_k,
            "RL_RATE_K": config.rl_rate_k, "RL_TILT_MAX": config.rl_tilt_max, "RL_HOLD_S": config.rl_hold_s,
            "RL_SPEED": config.rl_speed_m_s, "RL_DESCENT": config.rl_descent_m_s}
    return out


def _coerce(d: ParamDef, value: object) -> Value:
    """d.coerce(value), its ValueError naming the parameter and the value."""
    try:
        return d.coerce(value)
    except ValueError as refused:
        raise ValueError(f"{d.name} = {value!r}: {refused}") from None


def _checked(values: Mapping[str, Value]) -> dict[str, Value]:
    for name, value in values.items():
        _coerce(BY_NAME[name], value)
    return dict(values)


def resolve(values: Mapping[str, Value]) -> dict[str, Value]:
    """Every parameter: the given values (validated), defaults for the rest.

    Floats are read as their float32's shortest decimal. ValueError names an unknown
    parameter (with the close ones) or an invalid value.
    """
    for name in values:
        if name not in BY_NAME:
            raise ValueError(unknown(name, list(BY_NAME)))
    out: dict[str, Value] = {}
    for d in PARAMS:
        v = _coerce(d, values.get(d.name, d.default))
        out[d.name] = v if d.type == "int32" else decimal(v)
    return out


def gains_values(gains: SmcGains) -> dict[str, Value]:
    """The SMC_* parameters holding gains (e.g. from ``--gains FILE``); ValueError if out of range."""
    return _checked(_gain_values(gains))


def values_from_core(config: CoreConfig) -> dict[str, Value]:
    """The core's parameters holding config; ValueError naming what they cannot hold."""
    return _checked(_core_values(config))


def core_config_from(values: Mapping[str, Value]) -> CoreConfig:
    """CoreConfig from parameter values (missing names at their defaults), poly=None."""
    v = resolve(values)
    gains = SmcGains(name="params",
                     c=(v["SMC_Z_C"], v["SMC_R_C"], v["SMC_P_C"], v["SMC_Y_C"]),
                     k=(v["SMC_Z_K"], v["SMC_R_K"], v["SMC_P_K"], v["SMC_Y_K"]),
                     ki=(v["SMC_Z_KI"], v["SMC_R_KI"], v["SMC_P_KI"], v["SMC_Y_KI"]),
                     phi=(v["SMC_Z_PHI"], v["SMC_R_PHI"], v["SMC_P_PHI"], v["SMC_Y_PHI"]),
                     integ_max=(v["SMC_Z_IMAX"], v["SMC_R_IMAX"], v["SMC_P_IMAX"], v["SMC_Y_IMAX"]))
    return CoreConfig(
        gains=gains,
        kp=(v["POS_XY_KP"], v["POS_XY_KP"], v["POS_Z_KP"]),
        kd=(v["POS_XY_KD"], v["POS_XY_KD"], v["POS_Z_KD"]),
        feedforward=bool(v["POS_FF"]), angle_max=v["POS_ANG_MAX"],
        obs_l=(v["SMO_L_VEL"],) * 3 + (v["SMO_L_RATE"],) * 3,
        obs_k=(v["SMO_K_VEL"],) * 3 + (v["SMO_K_RATE"],) * 3,
        obs_delta=(v["SMO_D_VEL"],) * 3 + (v["SMO_D_RATE"],) * 3,
        fdi_threshold=v["FDI_THR"], fdi_persistence_s=v["FDI_PERSIST"], fdi_min_alt_m=v["FDI_MIN_ALT"],
        fdi_filter_s=v["FDI_FILT"], fdi_arm_delay_s=v["FDI_ARM_DELAY"],
        fdi_method=FDI_METHODS[v["FDI_METHOD"]], fdi_motor_tau_s=v["FDI_MOTOR_TAU"],
        fdi_residual_filter_s=v["FDI_RES_FILT"], fdi_manoeuvre_band=v["FDI_EXC_K"],
        fdi_baseline_s=v["FDI_BASE_TAU"], fdi_cusum_drift=v["FDI_CUSUM_K"], fdi_cusum_h=v["FDI_CUSUM_H"],
        reconfig=RECONFIG_MODES[v["RECONF_MODE"]],
        max_applied_loss=v["RECONF_MAX_LOSS"],
        rotor_loss=ROTOR_LOSS_MODES[v["RL_MODE"]], rl_threshold=v["RL_THR"], rl_window_s=v["RL_WIN"],
        rl_persistence_s=v["RL_PERSIST"], rl_opposite_ratio=v["RL_RHO"], rl_pos_kp=v["RL_POS_KP"],
        rl_pos_kd=v["RL_POS_KD"], rl_axis_k=v["RL_AXIS_K"], rl_rate_k=v["RL_RATE_K"], rl_tilt_max=v["RL_TILT_MAX"],
        rl_hold_s=v["RL_HOLD_S"], rl_speed_m_s=v["RL_SPEED"], rl_descent_m_s=v["RL_DESCENT"])


def nav_settings_from(values: Mapping[str, Value]) -> NavSettings:
    v = resolve(values)
    return NavSettings(speed_m_s=v["MIS_SPEED"], steps=bool(v["MIS_STEPS"]), takeoff_alt_m=v["MIS_TKOFF_ALT"],
                       accel_m_s2=v["NAV_ACC"], climb_speed_m_s=v["NAV_CLIMB_SPD"],
                       land_speed_m_s=v["NAV_LAND_SPD"], rtl_alt_m=v["RTL_ALT"])


def failsafe_settings_from(values: Mapping[str, Value]) -> FailsafeSettings:
    v = resolve(values)
    return FailsafeSettings(gcs_timeout_s=v["FS_GCS_TIMEOUT"], gcs_action=FailsafeAction(v["FS_GCS_ACTION"]),
                            plant_timeout_s=v["FS_PLANT_TIMEOUT"],
                            plant_action=PlantAction(v["FS_PLANT_ACTION"]),
                            fault_action=FailsafeAction(v["FS_FAULT_ACTION"]),
                            gps_timeout_s=v["FS_GPS_TIMEOUT"], gps_action=FailsafeAction(v["FS_GPS_ACTION"]))


def estimator_config_from(values: Mapping[str, Value]) -> EstimatorConfig:
    """EstimatorConfig from parameter values (missing names at their defaults)."""
    v = resolve(values)
    return EstimatorConfig(
        gyr_noise=v["EKF_GYR_NOISE"], acc_noise=v["EKF_ACC_NOISE"], gyr_b_noise=v["EKF_GYR_B_NOISE"],
        acc_b_noise=v["EKF_ACC_B_NOISE"], baro_b_noise=v["EKF_BARO_B_NOISE"],
        gps_delay_s=v["EKF_GPS_DELAY"], gps_p_noise=v["EKF_GPS_P_NOISE"], gps_v_noise=v["EKF_GPS_V_NOISE"],
        gps_p_gate=v["EKF_GPS_P_GATE"], gps_v_gate=v["EKF_GPS_V_GATE"],
        baro_noise=v["EKF_BARO_NOISE"], baro_gate=v["EKF_BARO_GATE"], baro_delay_s=v["EKF_BARO_DELAY"],
        head_noise=v["EKF_HEAD_NOISE"], hdg_gate=v["EKF_HDG_GATE"], mag_delay_s=v["EKF_MAG_DELAY"],
        mag_decl=v["EKF_MAG_DECL"], noaid_tout_s=v["EKF_NOAID_TOUT"], gps_hgt=float(v["EKF_GPS_HGT"]),
        init_att=v["EKF_INIT_ATT"], init_vel=v["EKF_INIT_VEL"], init_pos=v["EKF_INIT_POS"],
        gbias_init=v["EKF_GBIAS_INIT"], abias_init=v["EKF_ABIAS_INIT"],
        conv_att=v["EKF_CONV_ATT"], conv_yaw=v["EKF_CONV_YAW"], conv_vel=v["EKF_CONV_VEL"],
        conv_pos=v["EKF_CONV_POS"], conv_gps_t=v["EKF_CONV_GPS_T"], conv_ratio=v["EKF_CONV_RATIO"],
        gyr_max=v["EKF_GYR_MAX"], acc_max=v["EKF_ACC_MAX"], dt_max=v["EKF_DT_MAX"],
        level_std=v["EKF_LEVEL_STD"])


def estimator_vector_from(values: Mapping[str, Value]) -> np.ndarray:
    """The estimator's configuration vector (NEC, EC_* indices) from parameter values."""
    return estimator_config_from(values).vector()
