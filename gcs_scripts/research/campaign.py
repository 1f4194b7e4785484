"""Fault campaigns: a grid of single-motor faults flown on the batch simulator, one JSON
line per flight appended to DIR/results.jsonl as tasks finish, so a campaign that is
stopped resumes where it was and loses nothing.

Pure parts (the grid, tasks, parsing the results file, which points are left) are plain
functions; `run_campaign` wires them to an executor and the file.
"""
from __future__ import annotations

import concurrent.futures as cf
import fcntl
import functools
import json
import os
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import NamedTuple

import numpy as np

from firmware_py.core.config import RECONFIG_MODES
from gcs_scripts.research.executors import local_executor, set_task_threads
from sim_bridge.plant.world import PAPER, World

RESULTS = "results.jsonl"
PRELOAD = ("sim_bridge.runners.batch", "gcs_scripts.logs.metrics", "gcs_scripts.research.campaign")   # a worker's imports
TRAJECTORIES = ("helix", "square", "hover")
DEFAULT_LOSSES = tuple(round(0.05 * i, 2) for i in range(20))        # 0 .. 0.95
MAX_VEHICLES = 64                        # per batch: bounds a task's memory (log ~64 floats/sample/vehicle)
# Per-flight wall times are not repeatable; they go beside the summary, not in it.
_WALL_KEYS = ("wall_time_s", "real_time_factor")


class Point(NamedTuple):
    """One flight of the grid: fault of `motor` losing `loss` at `onset_s`, in the grid's world
    with its three seeds (airframe draw, wind, sensors) offset by `world_seed`."""
    trajectory: str
    reconfig: str
    noise_seed: int
    onset_s: float
    motor: int
    loss: float
    world_seed: int = 0

    @property
    def twin_key(self) -> tuple:
        """What the fault-free twin depends on: all but the fault."""
        return self.trajectory, self.reconfig, self.noise_seed, self.world_seed


@dataclass(frozen=True)
class Grid:
    motors: tuple[int, ...] = (1, 2, 3, 4)
    losses: tuple[float, ...] = DEFAULT_LOSSES
    onsets: tuple[float, ...] = (40.0,)
    trajectories: tuple[str, ...] = ("helix", "square")
    reconfigs: tuple[str, ...] = RECONFIG_MODES
    noise_seeds: tuple[int, ...] = (0,)
    duration_s: float = 100.0
    noise: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    log_hz: float = 50.0                 # must divide the 500 Hz control rate
    gains: str = "default"
    world: World = PAPER                 # the command line's default is world.DEFAULT
    world_seeds: tuple[int, ...] = (0,)  # offsets of the world's seeds: one draw, gust history and noise each

    def __post_init__(self) -> None:
        for name in ("motors", "losses", "onsets", "trajectories", "reconfigs", "noise_seeds", "world_seeds"):
            v = getattr(self, name)
            if not v:
                raise ValueError(f"{name}: at least one value")
            if len(set(v)) != len(v):
                raise ValueError(f"{name}: a value is repeated")
        if not set(self.motors) <= {1, 2, 3, 4}:
            raise ValueError("motors are 1-4")
        if not all(0.0 <= v <= 1.0 for v in self.losses):
            raise ValueError("losses are within 0-1")
        if not all(0.0 <= v < self.duration_s for v in self.onsets):
            raise ValueError(f"onsets must be within [0, duration {self.duration_s:g} s)")
        if bad := set(self.trajectories) - set(TRAJECTORIES):
            raise ValueError(f"unknown trajectory {sorted(bad)[0]!r}: one of {', '.join(TRAJECTORIES)}")
        if bad := set(self.reconfigs) - set(RECONFIG_MODES):
            raise ValueError(f"unknown reconfiguration {sorted(bad)[0]!r}: one of {', '.join(RECONFIG_MODES)}")
        if not all(isinstance(s, int) and s >= 0 for s in self.noise_seeds):
            raise ValueError("noise seeds are integers >= 0")
        if len(self.noise_seeds) > 1 and not any(self.noise):
            raise ValueError("several noise seeds without noise fly the same flight: give the noise std")
        if not all(isinstance(s, int) and s >= 0 for s in self.world_seeds):
            raise ValueError("world seeds are integers >= 0")
        w = self.world
        if len(self.world_seeds) > 1 and w.sensors == "ideal" and w.uncertainty_text == "none" \
                and w.wind.turbulence == "none":
            raise ValueError("several world seeds in a world without chance (ideal sensors, no uncertainty, "
                             "no turbulence) fly the same flight")
        sim_config(self, self.points()[0])             # SimConfig checks duration, rates, noise

    def points(self) -> list[Point]:
        return [Point(tr, rc, seed, float(on), int(m), float(loss), ws)
                for ws in self.world_seeds for tr in self.trajectories for rc in self.reconfigs
                for seed in self.noise_seeds for on in self.onsets for m in self.motors for loss in self.losses]

    def settings(self) -> dict:
        """What every flight of the campaign shares; stored on each line so a resume can
        tell a results file of another campaign."""
        return {"duration_s": float(self.duration_s), "noise": [float(v) for v in self.noise],
                "log_hz": float(self.log_hz), "gains": self.gains, "world": self.world.summary()}

    def world_of(self, p: Point) -> World:
        w = self.world
        return replace(w, uncertainty_seed=w.uncertainty_seed + p.world_seed, wind_seed=w.wind_seed + p.world_seed,
                       sensor_seed=w.sensor_seed + p.world_seed)


@functools.lru_cache(maxsize=8)
def _gains(name: str):
    from firmware_py.core.config import load_gains
    return load_gains(name)


def sim_config(grid: Grid, p: Point, faulty: bool = True):
    from firmware_py.core.config import CoreConfig
    from sim_bridge.plant.faults import MotorFault
    from sim_bridge.runners.offline import SimConfig
    # A 0 % loss is still a fault at onset: the flight has an "after the fault" to measure
    # (and a false detection to catch) and its twin, like every other point.
    return SimConfig(trajectory=p.trajectory, duration_s=grid.duration_s,
                     faults=(MotorFault(p.motor, p.loss, p.onset_s),) if faulty else (),
                     core=CoreConfig(gains=_gains(grid.gains), reconfig=p.reconfig),
                     log_hz=grid.log_hz, noise=tuple(grid.noise), noise_seed=p.noise_seed, world=grid.world_of(p))


# ----------------------------------------------------------------------------- tasks

@dataclass(frozen=True)
class Task:
    """Points sharing one fault-free twin, flown as one batch."""
    grid: Grid
    points: tuple[Point, ...] = field(default=())


def make_tasks(grid: Grid, points: Sequence[Point], per_task: int = 32) -> list[Task]:
    """Group by twin, then split each group evenly into batches of <= per_task flights
    (+1 twin <= MAX_VEHICLES): even chunks keep the workers' loads alike."""
    if not 1 <= per_task <= MAX_VEHICLES - 1:
        raise ValueError(f"flights per task must be within 1..{MAX_VEHICLES - 1}")
    groups: dict[tuple, list[Point]] = {}
    for p in points:
        groups.setdefault(p.twin_key, []).append(p)
    tasks = []
    for ps in groups.values():
        n = -(-len(ps) // per_task)
        for chunk in np.array_split(np.arange(len(ps)), n):
            tasks.append(Task(grid, tuple(ps[i] for i in chunk)))
    return tasks


def run_task(task: Task, numba_threads: int | None = None) -> list[dict]:
    """The result lines of a task's flights (deterministic but for `wall_s`)."""
    from gcs_scripts.logs.metrics import clean_json, record_summary
    set_task_threads(numba_threads)
    wall0 = time.perf_counter()
    recs = fly_with_twin([sim_config(task.grid, p) for p in task.points],
                         sim_config(task.grid, task.points[0], faulty=False))
    wall = (time.perf_counter() - wall0) / len(recs)
    settings = task.grid.settings()
    lines = []
    for p, rec in zip(task.points, recs):
        s = clean_json(record_summary(rec))
        for k in _WALL_KEYS:
            s.pop(k, None)
        lines.append({"point": p._asdict(), "settings": settings, "summary": s, "wall_s": wall})
    return lines


def fly_with_twin(cfgs: Sequence, twin_cfg) -> list:
    """Records of cfgs, each with twin_cfg's flight as vehicle 1, as `offline.simulate`
    flies them (record_summary then measures the deviation from the fault-free flight)."""
    from sim_bridge.runners.batch import simulate_batch
    # The twin has the members' noise seed, so it gets their draws, as simulate's twin does.
    twin, *recs = simulate_batch([twin_cfg, *cfgs])
    return [pair(rec, twin, cfg) for rec, cfg in zip(recs, cfgs)]


def pair(rec, twin, cfg):
    """rec (1 vehicle) with twin as vehicle 1, cut to rec's length as `simulate` cuts its
    twin when vehicle 0 fails."""
    n = len(rec.t)
    if len(twin.t) < n:
        raise RuntimeError(f"the fault-free flight failed ({twin.end_reason}): no reference to measure faults by")
    two = {name: np.concatenate([getattr(rec, name), getattr(twin, name)[:n]], axis=1)
           for name in ("x", "ref", "w_cmd", "w", "diag", "eff_true")}
    per_vehicle = {name: np.concatenate([getattr(rec, name), getattr(twin, name)])
                   for name in ("status", "detected", "t_detect", "isolated", "f_est_final")}
    return replace(rec, config=cfg, **two, **per_vehicle)


# ----------------------------------------------------------------------------- results file

class ResultsError(ValueError):
    """A results file that cannot be resumed: damaged, another campaign's, or in use."""


def point_key(d: dict) -> Point:
    return Point(str(d["trajectory"]), str(d["reconfig"]), int(d["noise_seed"]), float(d["onset_s"]),
                 int(d["motor"]), float(d["loss"]), int(d.get("world_seed", 0)))


def _campaign_line_key(rec: dict) -> Point:
    rec["settings"], rec["summary"]
    return point_key(rec["point"])


def parse_results(data: bytes, key: Callable[[dict], object] = _campaign_line_key,
                  kind: str = "campaign") -> tuple[list[dict], int]:
    """The lines of a results file and the byte length they cover. A torn last line (a
    kill mid-write: no newline, or not JSON) is left out; a bad line before it is an error.
    `key` reads a line's identity, raising on a line that is not one of this file's kind
    (the campaign's by default; fdi_bench has its own)."""
    lines, good = [], 0
    pieces = data.split(b"\n")          # a line is written with its newline: the last piece is '' or torn
    for i, piece in enumerate(pieces[:-1]):
        if piece.strip():
            try:
                rec = json.loads(piece)
                key(rec)
            except (ValueError, KeyError, TypeError):
                if i == len(pieces) - 2 and not pieces[-1]:
                    break                                   # the last line, damaged: dropped
                raise ResultsError(f"line {i + 1} is not a {kind} result") from None
            lines.append(rec)
        good += len(piece) + 1
    return lines, good


def read_results(path: Path) -> list[dict]:
    """The complete lines of a results file (the last per point if one was flown twice)."""
    lines, _ = parse_results(Path(path).read_bytes())
    return list({point_key(r["point"]): r for r in lines}.values())


def pending(points: Iterable[Point], lines: Iterable[dict], settings: dict) -> list[Point]:
    """Points not in the file yet; the file must be this campaign's (same settings)."""
    done = set()
    for r in lines:
        if r["settings"] != settings:
            raise ResultsError(f"the results file holds flights with other settings ({r['settings']}, "
                             f"not {settings}): use another --out")
        done.add(point_key(r["point"]))
    return [p for p in points if p not in done]


class ResultsFile:
    """Append-only JSON lines, one flight per line, each written whole and flushed; one
    writer at a time (an exclusive lock). lock=False reads it (no append), as a report does."""

    def __init__(self, path: Path, key: Callable[[dict], object] = _campaign_line_key, lock: bool = True,
                 kind: str = "campaign"):
        self.path = Path(path)
        if not lock:
            self._f = open(self.path, "rb")
            self.lines, _ = parse_results(self._f.read(), key, kind)
            return
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f = open(self.path, "a+b")
        try:
            fcntl.flock(self._f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            self._f.close()
            raise ResultsError(f"{self.path}: another run is writing it") from None
        self._f.seek(0)
        self.lines, good = parse_results(self._f.read(), key, kind)
        if good < self._f.tell():                       # drop a torn tail before appending
            self._f.truncate(good)

    def append(self, lines: Iterable[dict]) -> None:
        for line in lines:
            self._f.write(json.dumps(line, separators=(",", ":")).encode() + b"\n")
            self._f.flush()
        os.fsync(self._f.fileno())

    def close(self) -> None:
        self._f.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


# ----------------------------------------------------------------------------- dispatch

@dataclass
class Progress:
    done: int            # flights in the file
    total: int           # flights in the grid
    ran: int             # flights flown by this run
    elapsed_s: float

    @property
    def rate(self) -> float:
        return self.ran / self.elapsed_s if self.elapsed_s > 0 else 0.0

    def line(self, label: str = "campaign") -> str:
        left = (self.total - self.done) / self.rate if self.rate > 0 else None
        eta = f", about {left / 60:.1f} min left" if left is not None and self.done < self.total else ""
        return (f"{label}: {self.done}/{self.total} flights ({100 * self.done / self.total:.0f} %), "
                f"{self.elapsed_s:.0f} s, {self.rate:.2f} flights/s{eta}")


def run_campaign(grid: Grid, out: Path, executor: cf.Executor | None = None, *, per_task: int = 32,
                 progress: Callable[[Progress], None] | None = None) -> Progress:
    """Fly the grid points not yet in out/results.jsonl on `executor` (default: local
    processes), appending each task's lines as it finishes."""
    t0 = time.perf_counter()
    points = grid.points()
    with ResultsFile(Path(out) / RESULTS) as results:
        todo = pending(points, results.lines, grid.settings())
        prog = Progress(len(points) - len(todo), len(points), 0, 0.0)
        if not todo:
            return prog
        dispatch(executor, PRELOAD, [functools.partial(run_task, t, numba_threads=1)
                                     for t in make_tasks(grid, todo, per_task)], results, prog, t0, progress)
    return prog


def dispatch(executor: cf.Executor | None, preload: tuple[str, ...], calls: Sequence[Callable[[], list[dict]]],
             results: ResultsFile, prog: Progress, t0: float, progress: Callable[[Progress], None] | None) -> None:
    """Run each call (a task returning result lines) on `executor` (None: local processes
    preloading `preload`), appending its lines to `results` as it finishes."""
    own = executor is None
    ex = local_executor(preload=preload) if own else executor
    futures = [ex.submit(call) for call in calls]
    try:
        for fut in cf.as_completed(futures):
            lines = fut.result()
            results.append(lines)
            prog.done += len(lines)
            prog.ran += len(lines)
            prog.elapsed_s = time.perf_counter() - t0
            if progress:
                progress(prog)
    finally:
        for fut in futures:                        # stopped early: drop what has not started
            fut.cancel()
        if own:
            ex.shutdown(wait=True, cancel_futures=True)

