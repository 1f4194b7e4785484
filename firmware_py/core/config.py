"""Configuration of the flight-controller core: gains, observer, FDI, reconfiguration.

Frozen dataclasses, packed into one float64 vector for the compiled kernels.
Channel order for the SMC is [z, phi, theta, psi] as in the paper's Table II.
"""
from __future__ import annotations

import json
from dataclasses import asdict, dataclass, fields, replace
from importlib import resources
from pathlib import Path

import numpy as np

from firmware_py.core.calibration import load_calibration

RECONFIG_MODES = ("none", "addition", "scaling")
ROTOR_LOSS_MODES = ("off", "land", "hold")        # after a total rotor loss (rotor_loss.py)
FDI_METHODS = ("inversion", "polynomial", "residual")

# Layout of the packed vector (compile-time constants in the kernels).
C0, K0, KI0, PHI0, IMAX0 = 0, 4, 8, 12, 16        # SMC, 4 channels each
KP0, KD0 = 20, 23                                # position PD, x y z
FF, ANGMAX = 26, 27
OL0, OK0, ODL0 = 28, 34, 40                      # observer L, K, delta, 6 channels each
FDI_THR, FDI_PERSIST, FDI_MINALT, FDI_TAU, RECONF, FMAX, FDI_METHOD, FDI_DELAY = range(46, 54)
FDI_MTAU, FDI_BTAU, FDI_CK, FDI_CH, FDI_RTAU, FDI_EXC = range(54, 60)   # the residual detector's (fdi.py)
# After a total rotor loss (rotor_loss.py): recovery mode, detector, equilibrium, gains, limits
(RL_MODE, RL_THR, RL_WIN, RL_PERSIST, RL_RHO, RL_KP, RL_KD, RL_KN, RL_KW, RL_TILT, RL_HOLD, RL_SPEED,
 RL_DESCENT) = range(60, 73)
NCP = 73


@dataclass(frozen=True)
class SmcGains:
    """Sliding-mode gains per channel [z, phi, theta, psi].

    s = de + c e (error at rate level, notes item 3), u = g^-1 (qdd_d + c de - f~
    + k sat(s / phi) + ki * int(e)); phi is the boundary-layer width of sat().
    """
    name: str
    c: tuple[float, float, float, float]
    k: tuple[float, float, float, float]
    ki: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    phi: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    integ_max: tuple[float, float, float, float] = (2.0, 0.5, 0.5, 0.5)
    note: str = ""

    def __post_init__(self) -> None:
        for f in ("c", "k", "ki", "phi", "integ_max"):
            v = getattr(self, f)
            if len(v) != 4:
                raise ValueError(f"gains {self.name}: {f} needs 4 values [z, phi, theta, psi]")
            if not all(np.isfinite(x) for x in v):
                raise ValueError(f"gains {self.name}: {f} has a non-finite value")
            if any(x < 0 for x in v):
                raise ValueError(f"gains {self.name}: {f} must be >= 0")
        if any(x <= 0 for x in self.phi):
            raise ValueError(f"gains {self.name}: boundary layer phi must be > 0")

    def to_dict(self) -> dict:
        return asdict(self)


def load_gains(name_or_path: str) -> SmcGains:
    """A bundled gain set by name (`default`, `table2`, ...) or a JSON file by path."""
    p = Path(name_or_path)
    if p.suffix == ".json" and p.exists():
        data = json.loads(p.read_text())
    else:
        res = resources.files("firmware_py") / "data" / "gains" / f"{name_or_path}.json"
        if not res.is_file():
            names = sorted(r.name[:-5] for r in (resources.files("firmware_py") / "data" / "gains").iterdir()
                           if r.name.endswith(".json"))
            raise ValueError(f"unknown gains {name_or_path!r}: not a file, and not one of {names}")
        data = json.loads(res.read_text())
    if not isinstance(data, dict):
        raise ValueError("a gains file holds a JSON object {\"c\": [...], \"k\": [...], ...}")
    known = {f.name for f in fields(SmcGains)}
    extra = set(data) - known
    if extra:
        raise ValueError(f"gains file has unknown keys: {sorted(extra)}")
    data.setdefault("name", p.stem)
    missing = {"c", "k"} - set(data)
    if missing:
        raise ValueError(f"gains file lacks {sorted(missing)}")
    try:
        return SmcGains(**{k: (tuple(float(x) for x in v) if isinstance(v, list) else v)
                           for k, v in data.items()})
    except TypeError as err:                        # a number where a list belongs, ...
        raise ValueError(f"gains file: {err}") from None


@dataclass(frozen=True)
class CoreConfig:
    gains: SmcGains
    # PD position loop, eq (37), kp = 2, kd = 3; feedforward adds the reference
    # velocity and acceleration (notes item 6); False is the paper's form.
    kp: tuple[float, float, float] = (2.0, 2.0, 2.0)
    kd: tuple[float, float, float] = (3.0, 3.0, 3.0)
    feedforward: bool = True
    angle_max: float = 0.31                     # manufacturer's limit, notes item 7
    # Sliding-mode observer, eqs (16)-(22), channels [vx, vy, vz, p, q, r].
    obs_l: tuple[float, ...] = (40.0,) * 6      # Luenberger gain (eta), notes item 8
    obs_k: tuple[float, ...] = (0.1, 0.1, 0.1, 0.05, 0.05, 0.05)   # paper's K
    obs_delta: tuple[float, ...] = (0.01,) * 6  # sat() width of v_dis
    # Fault detection and isolation.
    fdi_threshold: float = 0.05                 # estimated loss that counts as a fault
    fdi_persistence_s: float = 0.10             # time above threshold before detection
    fdi_min_alt_m: float = 0.5                  # FDI off below (ground contact)
    fdi_filter_s: float = 0.02                  # low-pass of the loss estimate
    fdi_arm_delay_s: float = 1.0                # airborne this long before FDI starts
    fdi_method: str = "residual"                # the paper's world pins "inversion" (reproduce.py)
    # The residual detector (fdi_method "residual", fdi.py): its model of the motors' lag,
    # its signals' low-pass, the time constant of each motor's learned baseline, the CUSUM's
    # drift and threshold.
    fdi_motor_tau_s: float = 0.03
    fdi_residual_filter_s: float = 0.025
    fdi_manoeuvre_band: float = 2.5
    fdi_baseline_s: float = 5.0
    fdi_cusum_drift: float = 0.08
    fdi_cusum_h: float = 0.004
    reconfig: str = "addition"
    max_applied_loss: float = 0.95
    # After a total rotor loss (rotor_loss.py, docs/rotor_loss.md): off (fly on with the SMC,
    # which cannot hold it), land (hold, then land where the loss happened) or hold; the
    # detector's share threshold, window and persistence; the relaxed hover's opposite-rotor
    # ratio; its gains (position kp 1/s², kd 1/s, primary axis 1/s, rates 1/s), the tilt limit
    # of the primary axis, the hold before landing, the speed to the landing point, the descent.
    rotor_loss: str = "land"
    rl_threshold: float = 0.9
    rl_window_s: float = 0.05
    rl_persistence_s: float = 0.01
    rl_opposite_ratio: float = 0.3
    rl_pos_kp: float = 1.0
    rl_pos_kd: float = 1.8
    rl_axis_k: float = 2.0
    rl_rate_k: float = 25.0
    rl_tilt_max: float = 0.35
    rl_hold_s: float = 3.0
    rl_speed_m_s: float = 1.0
    rl_descent_m_s: float = 0.5
    # Polynomial loss map per motor, highest power first; None: the bundled calibration
    # (read only when fdi_method is "polynomial").
    poly: tuple[tuple[float, ...], ...] | None = None

    def __post_init__(self) -> None:
        if self.reconfig not in RECONFIG_MODES:
            raise ValueError(f"reconfig must be one of {RECONFIG_MODES}, not {self.reconfig!r}")
        if self.rotor_loss not in ROTOR_LOSS_MODES:
            raise ValueError(f"rotor_loss must be one of {ROTOR_LOSS_MODES}, not {self.rotor_loss!r}")
        if self.fdi_method not in FDI_METHODS:
            raise ValueError(f"fdi_method must be one of {FDI_METHODS}, not {self.fdi_method!r}")
        for f in fields(self):
            v = getattr(self, f.name)
            vals = v if isinstance(v, tuple) and f.name != "poly" else (v,)
            for x in vals:
                if isinstance(x, float) and not np.isfinite(x):
                    raise ValueError(f"core config: {f.name} is not finite")
        if not 0.0 < self.angle_max < 1.5:
            raise ValueError("angle_max must be in (0, 1.5) rad")

    def with_(self, **changes) -> "CoreConfig":
        return replace(self, **changes)

    def vector(self) -> np.ndarray:
        v = np.zeros(NCP)
        g = self.gains
        v[C0:C0 + 4] = g.c
        v[K0:K0 + 4] = g.k
        v[KI0:KI0 + 4] = g.ki
        v[PHI0:PHI0 + 4] = g.phi
        v[IMAX0:IMAX0 + 4] = g.integ_max
        v[KP0:KP0 + 3] = self.kp
        v[KD0:KD0 + 3] = self.kd
        v[FF] = 1.0 if self.feedforward else 0.0
        v[ANGMAX] = self.angle_max
        v[OL0:OL0 + 6] = self.obs_l
        v[OK0:OK0 + 6] = self.obs_k
        v[ODL0:ODL0 + 6] = self.obs_delta
        v[FDI_THR] = self.fdi_threshold
        v[FDI_PERSIST] = self.fdi_persistence_s
        v[FDI_MINALT] = self.fdi_min_alt_m
        v[FDI_TAU] = self.fdi_filter_s
        v[RECONF] = RECONFIG_MODES.index(self.reconfig)
        v[FMAX] = self.max_applied_loss
        v[FDI_METHOD] = FDI_METHODS.index(self.fdi_method)
        v[FDI_DELAY] = self.fdi_arm_delay_s
        v[FDI_MTAU] = self.fdi_motor_tau_s
        v[FDI_RTAU] = self.fdi_residual_filter_s
        v[FDI_EXC] = self.fdi_manoeuvre_band
        v[FDI_BTAU] = self.fdi_baseline_s
        v[FDI_CK] = self.fdi_cusum_drift
        v[FDI_CH] = self.fdi_cusum_h
        v[RL_MODE] = ROTOR_LOSS_MODES.index(self.rotor_loss)
        v[RL_THR] = self.rl_threshold
        v[RL_WIN] = self.rl_window_s
        v[RL_PERSIST] = self.rl_persistence_s
        v[RL_RHO] = self.rl_opposite_ratio
        v[RL_KP] = self.rl_pos_kp
        v[RL_KD] = self.rl_pos_kd
        v[RL_KN] = self.rl_axis_k
        v[RL_KW] = self.rl_rate_k
        v[RL_TILT] = self.rl_tilt_max
        v[RL_HOLD] = self.rl_hold_s
        v[RL_SPEED] = self.rl_speed_m_s
        v[RL_DESCENT] = self.rl_descent_m_s
        return v

    def poly_matrix(self) -> np.ndarray:
        """Polynomial coefficients per motor, padded to one width (highest power first)."""
        poly = self.poly
        if poly is None:
            if self.fdi_method != "polynomial":
                return np.zeros((4, 1))
            poly = load_calibration().poly
        deg = max(len(p) for p in poly)
        out = np.zeros((4, deg))
        for i, p in enumerate(poly):
            out[i, deg - len(p):] = p
        return out
