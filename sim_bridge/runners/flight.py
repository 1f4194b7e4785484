"""What an offline flight is and what it produced: its configuration (SimConfig), its record
(FlightRecord) and the rule that ends it early (failure_code), shared by the runners that fly
the autopilot's core on the plant without MAVLink: the batch simulator's compiled loop
(batch.py, which also flies offline.simulate's trajectories) and the mission runner
(offline.py)."""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from firmware_py.airframe import Airframe, load_airframe
from firmware_py.core.config import CoreConfig, load_gains
from firmware_py.core.jit import kernel
from firmware_py.core.reference import REF_PSI, REF_X, REF_Y, REF_Z
from firmware_py.core.state import NX, X_PHI, X_PSI, X_THETA, X_X, X_Y, X_Z
from firmware_py.frames import Home
from firmware_py.mavlink.params import ParamTable
from firmware_py.params.binding import values_from_core
from firmware_py.params.declarations import PARAMS
from sim_bridge.plant.dynamics import CRASHED
from sim_bridge.plant.faults import MotorFault
from sim_bridge.plant.plant import noise_std
from sim_bridge.plant.world import PAPER, World

CHECK_EVERY = 25           # periods between divergence checks
SETTLE_MAX_S = 120.0       # simulated: an estimator not converged on the ground by then will not be


@dataclass(frozen=True)
class SimConfig:
    trajectory: str = "helix"
    trajectory_params: tuple = ()             # ((name, value), ...)
    duration_s: float = 100.0
    faults: tuple[MotorFault, ...] = ()
    core: CoreConfig = field(default_factory=lambda: CoreConfig(gains=load_gains("default")))
    airframe: Airframe = field(default_factory=lambda: load_airframe("pelican"))
    control_hz: float = 500.0
    physics_substeps: int = 2                 # RK4 steps per control period: 1 kHz
    log_hz: float = 250.0
    fault_free_companion: bool = True
    crash_speed_mps: float = 3.0
    crash_angle_rad: float = 0.8
    diverge_pos_m: float = 50.0
    diverge_angle_rad: float = 1.4
    # A mission instead of an analytic trajectory: the autopilot's whole logic (Vehicle:
    # modes, navigator, core) flies it, armed in mission mode at t = 0, exactly as a
    # lockstep flight over MAVLink does. params: autopilot parameters on top of `core`.
    mission: tuple = ()
    params: tuple = ()                        # ((NAME, value), ...)
    start: tuple | None = None                # (x, y, z, psi) initial pose; None: ref start
    home: Home = field(default_factory=Home)
    # Sensor noise (plant.noise_std groups pos, vel, att, rate; SI std), drawn as the Plant
    # draws it: one standard_normal(NX) per period from default_rng(noise_seed). A fault-free
    # twin gets the same draws, so the two differ by the fault alone.
    noise: tuple = (0.0, 0.0, 0.0, 0.0)
    noise_seed: int = 0
    # The world (sim_bridge/plant/world.py): physics, true airframe draw, wind. A fault-free
    # twin flies the same airframe in the same wind.
    world: World = PAPER
    # A detector plug-in flown in place of the bundled FDI (firmware_py/fdi_plugin.py: a spec,
    # MODULE:CLASS, FILE.py:CLASS or bundled:METHOD; '' none). The bundled one (core.fdi_method)
    # runs beside it and takes over if it fails. The batch flies it at Python speed.
    fdi_plugin: str = ""

    def __post_init__(self) -> None:
        if not (np.isfinite(self.duration_s) and self.duration_s > 0):
            raise ValueError("duration must be a finite number of seconds > 0")
        if not (np.isfinite(self.control_hz) and 10 <= self.control_hz <= 10000):
            raise ValueError("control rate must be in [10, 10000] Hz")
        if int(self.physics_substeps) != self.physics_substeps or self.physics_substeps < 1:
            raise ValueError("physics substeps must be an integer >= 1")
        ratio = self.control_hz / self.log_hz
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ValueError("log rate must divide the control rate")
        if len(self.noise) != 4:
            raise ValueError("noise is four std values: pos, vel, att, rate")
        noise_std(*self.noise)                         # raises on a bad value
        if int(self.noise_seed) != self.noise_seed or self.noise_seed < 0:
            raise ValueError("noise seed must be an integer >= 0")

    @property
    def noise_vector(self) -> np.ndarray | None:
        """Per-component std (NX), or None without noise."""
        std = noise_std(*self.noise)
        return std if np.any(std > 0) else None

    @property
    def n_vehicles(self) -> int:
        return 2 if (self.faults and self.fault_free_companion) else 1


@dataclass
class FlightRecord:
    """What a flight produced, sampled at log_hz. Vehicle 0 is the flight asked for."""
    config: SimConfig
    t: np.ndarray            # (T,)
    x: np.ndarray            # (T, N, NX) true state
    ref: np.ndarray          # (T, N, NREF)
    w_cmd: np.ndarray        # (T, N, 4) rotor commands from the firmware
    w: np.ndarray            # (T, N, 4) actual rotor speeds
    diag: np.ndarray         # (T, N, ND) firmware diagnostics
    eff_true: np.ndarray     # (T, N, 4) plant truth, for logs and metrics only
    status: np.ndarray       # (N,) final plant status
    completed: bool
    end_reason: str
    sim_time_s: float
    wall_time_s: float
    detected: np.ndarray     # (N,) bool
    t_detect: np.ndarray     # (N,)
    isolated: np.ndarray     # (N, 4) bool
    f_est_final: np.ndarray  # (N, 4)
    x_est: np.ndarray | None = None   # (T, N, NX) the autopilot's estimate, when it flew on sensors
    t_takeoff: np.ndarray | None = None   # (N,) plant time (s) at t = 0 of the flight: 0, or the
                                          # end of the estimator's settling on the ground
    detector_failures: tuple = ()         # ((t, why), ...) of vehicle 0's detector plug-in (fdi_plugin.py)


def initial_state(ref0: np.ndarray) -> np.ndarray:
    """Resting on the ground below the reference's start."""
    x = np.zeros(NX)
    x[X_X], x[X_Y] = ref0[REF_X], ref0[REF_Y]
    x[X_Z] = 0.0
    x[X_PSI] = ref0[REF_PSI]
    return x


# Why a flight ended early: failure_code's answers, failure's words.
FAIL_NONE, FAIL_CRASHED, FAIL_NON_FINITE, FAIL_ATTITUDE, FAIL_POSITION, FAIL_NOT_SETTLED = range(6)


@kernel
def failure_code(x, ref, status, diverge_angle, diverge_pos):
    """The one divergence rule, compiled for the batch simulator's loop: FAIL_* (0: fly on)."""
    if status == CRASHED:
        return FAIL_CRASHED
    for j in range(NX):
        if not math.isfinite(x[j]):
            return FAIL_NON_FINITE
    if abs(x[X_PHI]) > diverge_angle or abs(x[X_THETA]) > diverge_angle:
        return FAIL_ATTITUDE
    if math.hypot(math.hypot(x[X_X] - ref[REF_X], x[X_Y] - ref[REF_Y]),
                  x[X_Z] - ref[REF_Z]) > diverge_pos:
        return FAIL_POSITION
    return FAIL_NONE


def failure_text(code: int, cfg: SimConfig) -> str:
    return ("", "crashed (hard ground impact)", "diverged (non-finite state)",
            "diverged (attitude beyond %.2f rad)" % cfg.diverge_angle_rad,
            "diverged (position error beyond %.0f m)" % cfg.diverge_pos_m,
            "not flown (the estimator did not converge within %g s on the ground)" % SETTLE_MAX_S)[code]


def failure(x, ref, status: int, cfg: SimConfig) -> str:
    """Why a vehicle (state x, reference ref) cannot go on ('' if it can)."""
    return failure_text(failure_code(x, ref, int(status), cfg.diverge_angle_rad, cfg.diverge_pos_m), cfg)


def autopilot_table(cfg: SimConfig) -> ParamTable:
    """The autopilot's parameters for cfg: its core settings, then cfg.params."""
    table = ParamTable(PARAMS)
    for name, value in list(values_from_core(cfg.core).items()) + list(cfg.params):
        if (reason := table.set(name, value)) is not None:
            raise ValueError(f"parameter {name} = {value!r}: {reason}")
    table.set("LOOP_RATE", int(round(cfg.control_hz)))
    return table


