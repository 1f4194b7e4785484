"""`aftc fdi-bench`: the fault detectors measured by Monte Carlo on the batch simulator.

Fault-free flights and faulty flights (a random motor losing 5-95 % at a random onset, on a
random trajectory, in a random wind, each flight its own airframe draw, gusts and sensor
noise) under a named world profile, each flown once per detector with the same draws, so
the detectors are compared flight by flight. One JSON line per flight is appended to
DIR/results.jsonl as tasks finish (campaign.ResultsFile): a stopped benchmark resumes where
it was. `fdi_report.py` turns the file into statistics, figures and a report.

Every draw comes from numpy's default_rng([seed, kind, index]) (kind 0 fault-free, 1 faulty):
fault-free flight `index` of seed `seed` is the same flight on any machine, executor or
resume, whatever the counts, so a benchmark grown to more flights flies only the new ones.
"""
from __future__ import annotations

import concurrent.futures as cf
import functools
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np

from firmware_py.core.config import FDI_METHODS
from gcs_scripts.research.campaign import MAX_VEHICLES, RESULTS, Progress, ResultsError, ResultsFile, dispatch
from gcs_scripts.research.executors import set_task_threads

PRELOAD = ("sim_bridge.runners.batch", "gcs_scripts.research.fdi_bench")   # a worker's imports
TRAJECTORIES = ("helix", "square", "hover")
LOSS_RANGE = (0.05, 0.95)
ONSET_MARGIN_S = 20.0          # onsets uniform in [margin, duration - margin] (a quarter of shorter flights)
STAT_WINDOW_S = 1.0            # a faulty flight's test statistic: its maximum up to this after onset
ESTIMATE_WINDOW_S = (1.0, 3.0)  # the loss estimate: its mean over onset + this window


@dataclass(frozen=True)
class Profile:
    """A named world: plant, sensors, airframe uncertainty, turbulence, and the range of the
    steady wind drawn per flight (speed uniform in [0, wind_max], direction uniform)."""
    name: str
    plant: str
    sensors: str
    uncertainty: str
    turbulence: str
    wind_max_mps: float
    description: str


PROFILES = {p.name: p for p in (
    Profile("ideal", "paper", "ideal", "none", "none", 0.0,
            "the paper's world: its model as the plant, the exact state, no wind"),
    Profile("realistic", "6dof", "realistic", "realistic", "moderate", 5.0,
            "6-DOF plant, PX4 Gazebo sensor noise through the EKF, the realistic airframe draw "
            "(mass 10 %, inertia 20 %, b and d 5 %, per motor 3 %, arm 2 %, tau 20-50 ms), "
            "moderate Dryden turbulence, steady wind 0-5 m/s"),
    Profile("harsh", "6dof", "realistic", "mass=20%,inertia=30%,b=10%,d=10%,motor=5%,arm=3%,tau=20-80ms",
            "severe", 8.0,
            "6-DOF plant, sensors as realistic, twice the airframe scatter, severe turbulence, "
            "steady wind 0-8 m/s"),
)}


class Flight(NamedTuple):
    """One benchmark flight: the index-th fault-free (or faulty) draw, flown with `detector`."""
    faulty: bool
    index: int
    detector: str
    motor: int            # 1-4, 0 fault-free
    loss: float
    onset_s: float
    trajectory: str
    world_seed: int
    wind_mps: float
    wind_from_deg: float


@dataclass(frozen=True)
class Bench:
    profile: str = "realistic"
    fault_free: int = 1000
    faulty: int = 1000
    detectors: tuple[str, ...] = ("residual", "inversion")
    trajectories: tuple[str, ...] = TRAJECTORIES
    duration_s: float = 100.0
    seed: int = 0
    log_hz: float = 50.0

    def __post_init__(self) -> None:
        if self.profile not in PROFILES:
            raise ValueError(f"unknown profile {self.profile!r}: one of {', '.join(PROFILES)}")
        if self.fault_free < 0 or self.faulty < 0 or self.fault_free + self.faulty == 0:
            raise ValueError("flights: fault-free and faulty counts >= 0, at least one flight")
        if not self.detectors or len(set(self.detectors)) != len(self.detectors):
            raise ValueError("detectors: at least one, none repeated")
        if bad := {d for d in self.detectors if not is_plugin(d)} - set(FDI_METHODS):
            raise ValueError(f"unknown detector {sorted(bad)[0]!r}: one of {', '.join(FDI_METHODS)}, "
                             "or a plug-in MODULE:CLASS (FILE.py:CLASS)")
        for d in filter(is_plugin, self.detectors):
            from firmware_py.fdi_plugin import load_detector
            load_detector(d)                     # a bad plug-in said before any flight
        if not self.trajectories or (bad := set(self.trajectories) - set(TRAJECTORIES)):
            raise ValueError(f"trajectories: one or more of {', '.join(TRAJECTORIES)}")
        if not (np.isfinite(self.duration_s) and 20.0 <= self.duration_s <= 3600.0):
            raise ValueError("duration must be within 20-3600 s")
        if not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError("seed: an integer >= 0")

    def flights(self) -> list[Flight]:
        draws = [draw_flight(self, False, i) for i in range(self.fault_free)]
        draws += [draw_flight(self, True, i) for i in range(self.faulty)]
        return [d._replace(detector=det) for d in draws for det in self.detectors]

    @property
    def onset_margin_s(self) -> float:
        return min(ONSET_MARGIN_S, 0.25 * self.duration_s)

    def settings(self) -> dict:
        """What every flight shares, the detectors' settings with it (the FDI_* parameters at
        their defaults); stored on each line so a resume can tell another bench's file."""
        return {"profile": self.profile, "duration_s": float(self.duration_s), "seed": self.seed,
                "log_hz": float(self.log_hz), "trajectories": list(self.trajectories), "fdi": fdi_settings()}


def is_plugin(detector: str) -> bool:
    """A detector plug-in's spec (fdi_plugin.py), flown beside the default bundled detector."""
    return ":" in detector


def fdi_settings() -> dict:
    """The core's FDI settings the flights fly with (CoreConfig's defaults)."""
    from firmware_py.core.config import CoreConfig, load_gains
    c = CoreConfig(gains=load_gains("default"))
    return {f: getattr(c, f) for f in c.__dataclass_fields__ if f.startswith("fdi_") and f != "fdi_method"}


def draw_flight(bench: Bench, faulty: bool, index: int) -> Flight:
    """The index-th fault-free (or faulty) flight of the bench's seed, detector unset."""
    rng = np.random.default_rng([bench.seed, int(faulty), index])
    traj = bench.trajectories[int(rng.integers(len(bench.trajectories)))]
    wind = float(rng.uniform(0.0, PROFILES[bench.profile].wind_max_mps))
    wind_dir = float(rng.uniform(0.0, 360.0))
    world_seed = int(rng.integers(2**31 - 1))
    motor, loss, onset = 0, 0.0, 0.0
    if faulty:
        motor = int(rng.integers(1, 5))
        loss = round(float(rng.uniform(*LOSS_RANGE)), 4)
        margin = bench.onset_margin_s
        onset = round(float(rng.uniform(margin, bench.duration_s - margin)), 3)
    return Flight(faulty, index, "", motor, loss, onset, traj, world_seed, round(wind, 3), round(wind_dir, 1))


def flight_key(d: dict) -> tuple:
    return bool(d["faulty"]), int(d["index"]), str(d["detector"])


def _line_key(rec: dict) -> tuple:
    rec["settings"], rec["result"]
    return flight_key(rec["flight"])


def world_of(bench: Bench, f: Flight):
    from sim_bridge.plant.uncertainty import parse_uncertainty
    from sim_bridge.plant.wind_params import WindParams
    from sim_bridge.plant.world import World
    p = PROFILES[bench.profile]
    wind = WindParams(speed_mps=f.wind_mps, from_deg=f.wind_from_deg, turbulence=p.turbulence) \
        if p.plant == "6dof" else WindParams()
    return World(plant=p.plant, sensors=p.sensors, uncertainty=parse_uncertainty(p.uncertainty),
                 uncertainty_text=p.uncertainty, wind=wind, uncertainty_seed=f.world_seed,
                 wind_seed=f.world_seed, sensor_seed=f.world_seed)


def sim_config(bench: Bench, f: Flight):
    from firmware_py.core.config import CoreConfig, load_gains
    from sim_bridge.plant.faults import MotorFault
    from sim_bridge.runners.flight import SimConfig
    faults = (MotorFault(f.motor, f.loss, f.onset_s),) if f.faulty else ()
    return SimConfig(trajectory=f.trajectory, duration_s=bench.duration_s, faults=faults,
                     # the detectors of a partial loss compared alone: the total-loss recovery
                     # (rotor_loss.py, on by default) off, so that a 90 % loss is theirs to find
                     core=CoreConfig(gains=load_gains("default"), rotor_loss="off",
                                     **({} if is_plugin(f.detector) else {"fdi_method": f.detector})),
                     log_hz=bench.log_hz, fault_free_companion=False, world=world_of(bench, f),
                     fdi_plugin=f.detector if is_plugin(f.detector) else "")


def flight_result(rec, f: Flight) -> dict:
    """What the report needs of one flight: outcome, detection, isolation, the loss estimate
    and the test statistic's maxima (for the ROC; a plug-in's: its largest loss estimate)."""
    from firmware_py.core.flight_core import D_FFILT, D_STAT
    t = rec.t
    if is_plugin(f.detector):
        smax = np.maximum.accumulate(np.nan_to_num(np.nanmax(rec.diag[:, 0, D_FFILT:D_FFILT + 4], axis=1)))
    else:
        smax = np.nanmax(rec.diag[:, 0, D_STAT:D_STAT + 4], axis=1)     # the running maximum (flight_core)
    onset = f.onset_s if f.faulty else np.inf
    before = np.nonzero(t < onset)[0]
    after = np.nonzero(t < onset + STAT_WINDOW_S)[0]
    out = {"completed": bool(rec.completed), "end_reason": rec.end_reason, "flown_s": float(rec.sim_time_s),
           "detected": bool(rec.detected[0]),
           "t_detect": float(rec.t_detect[0]) if rec.detected[0] else None,
           "isolated": [int(j) + 1 for j in np.nonzero(rec.isolated[0])[0]],
           "stat_before": float(smax[before[-1]]) if len(before) else 0.0,
           "stat_after": float(smax[after[-1]]) if f.faulty and len(after) > len(before) else None,
           "estimate": None}
    if f.faulty:
        w = (t >= onset + ESTIMATE_WINDOW_S[0]) & (t < onset + ESTIMATE_WINDOW_S[1])
        if w.any() and t[-1] >= onset + ESTIMATE_WINDOW_S[1] - 1.0 / rec.config.log_hz:
            out["estimate"] = float(np.nanmean(rec.diag[w, 0, D_FFILT + f.motor - 1]))
    return out


def run_task(bench: Bench, flights: Sequence[Flight], numba_threads: int | None = None) -> list[dict]:
    """The result lines of one batch of flights (deterministic but for wall_s)."""
    from sim_bridge.runners.batch import simulate_batch
    set_task_threads(numba_threads)
    wall0 = time.perf_counter()
    recs = simulate_batch([sim_config(bench, f) for f in flights])
    wall = (time.perf_counter() - wall0) / len(recs)
    settings = bench.settings()
    return [{"flight": f._asdict(), "settings": settings, "result": flight_result(r, f), "wall_s": wall}
            for f, r in zip(flights, recs)]


def read_results(path: Path) -> list[dict]:
    """The complete lines of a bench's results file (the last per flight)."""
    with ResultsFile(Path(path), key=_line_key, lock=False, kind="fdi-bench") as f:
        return list({flight_key(r["flight"]): r for r in f.lines}.values())


def run_bench(bench: Bench, out: Path, executor: cf.Executor | None = None, *, per_task: int = 32,
              progress: Callable[[Progress], None] | None = None) -> Progress:
    """Fly the flights not yet in out/results.jsonl on `executor` (default: local processes)."""
    if not 1 <= per_task <= MAX_VEHICLES:
        raise ValueError(f"flights per task must be within 1..{MAX_VEHICLES}")
    t0 = time.perf_counter()
    flights = bench.flights()
    settings = bench.settings()
    with ResultsFile(Path(out) / RESULTS, key=_line_key, kind="fdi-bench") as results:
        done = set()
        for r in results.lines:
            if r["settings"] != settings:
                raise ResultsError(f"the results file holds flights of another benchmark ({r['settings']}, "
                                   f"not {settings}): use another --out")
            done.add(flight_key(r["flight"]))
        todo = [f for f in flights if (f.faulty, f.index, f.detector) not in done]
        prog = Progress(len(flights) - len(todo), len(flights), 0, 0.0)
        if not todo:
            return prog
        # one detector per task, chunks of per_task in draw order
        tasks = []
        for det in bench.detectors:
            mine = [f for f in todo if f.detector == det]
            tasks += [mine[i:i + per_task] for i in range(0, len(mine), per_task)]
        dispatch(executor, PRELOAD, [functools.partial(run_task, bench, t, numba_threads=1) for t in tasks],
                 results, prog, t0, progress)
    return prog
