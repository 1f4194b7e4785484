"""Detector plug-ins: a researcher's fault detector flown in place of the bundled one.

The protocol, `Detector`: each control period a plug-in is shown the period's measurements and
commands (`Measurements`, arrays over N vehicles: one in the autopilot, the whole batch on the
batch simulator) and returns each motor's loss estimate and isolation flag (`Estimate`). The
bundled detectors implement it (`BundledDetector`: residual, inversion, polynomial, the
compiled kernels of fdi.py), and so does any class with `name`, `reset` and `update`:

    class MyDetector:
        name = "mine"
        def reset(self, n, airframe, dt): self.sum = np.zeros((n, 4))
        def update(self, m):            # m: Measurements
            ...
            return Estimate(loss, isolated)

flown with `--fdi-plugin module:MyDetector` (or `path/to/file.py:MyDetector`) by `aftc
simulate`, `aftc sitl`, `aftc-autopilot` and `aftc fdi-bench --detectors`, or passed as an
object to `simulate_batch(..., detector=...)`.

Timing: the plug-in sees period k's measurements and commands after the core has flown period
k, and the reconfiguration uses its estimate from period k + 1: one control period of latency
(2 ms at 500 Hz), as between two modules of a real autopilot. The bundled detector
(FDI_METHOD) keeps running beside it on the same inputs, so that a plug-in that fails hands
over to a detector that is warm.

Containment, `PluggedDetector`: a plug-in that raises, stalls past its budget (wall clock), or
returns an estimate that is not finite or not of the batch's shape is out for the rest of the
flight, on every vehicle (or on the one whose row is bad), and the bundled detector flies on;
`failures` says why, for the caller to report (the autopilot: STATUSTEXT and its log). A call
that stalls is left to finish on its daemon thread, which never holds a process's exit.

Where it runs: in the autopilot's process (SITL, and the offline mission runner), and at
Python speed on the batch simulator, whose compiled loop then steps a period at a time (one
plug-in call a period for all N vehicles).
"""
from __future__ import annotations

import importlib
import importlib.util
import queue
import sys
import threading
import traceback
from dataclasses import replace
from pathlib import Path
from typing import NamedTuple, Protocol, runtime_checkable

import numpy as np

from firmware_py.airframe import Airframe
from firmware_py.core.config import FDI_METHODS, CoreConfig, load_gains
from firmware_py.core.fdi import R_ACC, R_EXT, R_EXT_ISO, R_EXT_LOSS, R_EXT_SCALE, R_EXT_T, R_ADAPT
from firmware_py.core.flight_core import D_INJ, CoreState, FlightCore
from firmware_py.core.state import NX

BUDGET_S = 1.0       # wall-clock time a plug-in's update may take before it counts as stalled
RESET_BUDGET_S = 120.0  # its reset and first update (which may load a model, compile a kernel)


class Measurements(NamedTuple):
    """One control period of N vehicles, as the core flew it."""
    t: float                    # s, the flight's clock (take-off at 0 on sensors)
    dt: float                   # s, the control period
    x: np.ndarray               # (N, NX) measured state (state.py: position, velocity, Euler angles, their rates)
    specific_force: np.ndarray  # (N, 3) m/s^2, world ENU: the estimator's bias-corrected accelerometer (+g up
                                # in a hover); NaN on the exact state (no sensors): take it from the velocity
    w_applied: np.ndarray       # (N, 4) rad/s, the commands the rotors followed over the period ending at t
    w_cmd: np.ndarray           # (N, 4) rad/s, the commands the core gave at t
    injection: np.ndarray       # (N, 6) the sliding-mode observer's injection v_eq at t (observer.py)


class Estimate(NamedTuple):
    """A detector's answer for N vehicles."""
    loss: np.ndarray                      # (N, 4) each motor's loss of effectiveness, 0 healthy .. 1 lost
    isolated: np.ndarray                  # (N, 4) bool: the motors the reconfiguration compensates
    thrust_scale: np.ndarray | None = None  # (N,) delivered over modelled thrust (None: 1, as modelled)


@runtime_checkable
class Detector(Protocol):
    name: str

    def reset(self, n: int, airframe: Airframe, dt: float) -> None:
        """A new flight of n vehicles of this airframe, at this control period."""

    def update(self, m: Measurements) -> Estimate:
        """One period: the estimate the reconfiguration uses from the next."""


class BundledDetector:
    """The bundled detectors behind the protocol: fdi.py's compiled kernels on their own state."""

    def __init__(self, method: str = "residual", config: CoreConfig | None = None) -> None:
        if method not in FDI_METHODS:
            raise ValueError(f"unknown bundled detector {method!r}: one of {', '.join(FDI_METHODS)}")
        self.name = method
        self.config = replace(config or CoreConfig(gains=load_gains("default")), fdi_method=method)
        self._core: FlightCore | None = None
        self._state = CoreState.new(0)

    def reset(self, n: int, airframe: Airframe, dt: float) -> None:
        self._core = FlightCore(self.config, airframe, dt)
        self._state = CoreState.new(n)
        scratch = CoreState.new(n)        # the kernel compiled or loaded now, not in a period
        self._core.detect(scratch, np.zeros((n, NX)), np.full((n, 3), np.nan), np.zeros((n, 6)), np.zeros((n, 4)), 0.0)

    def update(self, m: Measurements) -> Estimate:
        s = self._state
        self._core.detect(s, m.x, m.specific_force, m.injection, m.w_applied, m.t)
        scale = s.det[:, R_ADAPT].copy() if self.name == "residual" else None
        return Estimate(s.f_filt.copy(), s.isolated.copy(), scale)


def absolute_spec(spec: str) -> str:
    """spec with its file made absolute (for a process started in another directory)."""
    where, sep, cls = spec.rpartition(":")
    return f"{Path(where).resolve()}:{cls}" if sep and where.endswith(".py") else spec


def load_detector(spec: str) -> Detector:
    """A detector from a spec: `bundled:residual` (inversion, polynomial), `package.module:Class`
    or `path/to/file.py:Class` (the class is called without arguments)."""
    where, sep, cls = spec.rpartition(":")
    if not sep or not where or not cls:
        raise ValueError(f"a detector plug-in is MODULE:CLASS or FILE.py:CLASS, not {spec!r}")
    if where == "bundled":
        return BundledDetector(cls)
    try:
        if where.endswith(".py"):
            path = Path(where)
            if not path.is_file():
                raise ValueError(f"no detector plug-in file {where}")
            name = f"aftc_fdi_plugin_{path.stem}"
            spec_ = importlib.util.spec_from_file_location(name, path)
            module = importlib.util.module_from_spec(spec_)
            sys.modules[name] = module
            spec_.loader.exec_module(module)
        else:
            module = importlib.import_module(where)
    except ValueError:
        raise
    except Exception as e:           # the plug-in's own import: said, not a traceback
        raise ValueError(f"detector plug-in {spec}: cannot import {where}: {type(e).__name__}: {e}") from e
    try:
        detector = getattr(module, cls)()
    except AttributeError:
        raise ValueError(f"detector plug-in {spec}: {where} has no {cls}") from None
    except Exception as e:
        raise ValueError(f"detector plug-in {spec}: {cls}() raised {type(e).__name__}: {e}") from e
    if not isinstance(detector, Detector):
        raise ValueError(f"detector plug-in {spec}: {cls} lacks the protocol's name, reset(n, airframe, dt) "
                         "and update(measurements)")
    return detector


class _Stalled(Exception):
    pass


class _Worker:
    """Calls on a daemon thread of their own, waited for within a budget."""

    def __init__(self) -> None:
        self._jobs: queue.SimpleQueue = queue.SimpleQueue()
        self._done: queue.SimpleQueue = queue.SimpleQueue()
        threading.Thread(target=self._run, name="aftc-fdi-plugin", daemon=True).start()

    def _run(self) -> None:
        while True:
            fn, args = self._jobs.get()
            try:
                self._done.put((True, fn(*args)))
            except BaseException as e:            # the plug-in's, carried to the caller
                self._done.put((False, e))

    def call(self, budget_s: float, fn, *args):
        self._jobs.put((fn, args))
        try:
            ok, value = self._done.get(timeout=budget_s)
        except queue.Empty:
            raise _Stalled(f"no answer within {budget_s:g} s") from None
        if not ok:
            raise value
        return value


class PluggedDetector:
    """A plug-in in the loop of N vehicles, contained: `after_period(cs, t, diag)` after each
    core period shows it the period and writes its estimate into the core's memory
    (CoreState.det R_EXT...) for the next; `reset()` with the core's memory for a new flight.
    A failure takes it out (`failures`) for as long as this object lives: a plug-in that
    failed once is not trusted again."""

    def __init__(self, detector: Detector, n: int, airframe: Airframe, dt: float,
                 budget_s: float | None = None) -> None:
        self.detector = detector
        self.name = str(getattr(detector, "name", type(detector).__name__))
        self.n = n
        self.airframe = airframe
        self.dt = dt
        self.budget_s = BUDGET_S if budget_s is None else budget_s
        self.active = np.ones(n, dtype=bool)
        self.failures: list[tuple[float, int | None, str, str]] = []   # (t, vehicle or None: all, why, traceback)
        self._reported = 0                # failures said by new_failures so far
        self._worker = _Worker()
        self._detected = np.zeros(n, dtype=bool)
        self._w_last = np.zeros((n, 4))   # the core's last command: what the rotors follow next
        self.reset()

    def reset(self) -> None:
        """A new flight (a fresh CoreState): the plug-in's reset, unless it is out."""
        self._detected[:] = False
        self._w_last[:] = 0.0
        self._first = True
        if self.active.any():
            try:
                self._worker.call(RESET_BUDGET_S, self.detector.reset, self.n, self.airframe, self.dt)
            except Exception as e:
                self._fail(0.0, None, e)

    def _fail(self, t: float, i: int | None, e: BaseException | str) -> None:
        if isinstance(e, BaseException):
            why = "stalled: " + str(e) if isinstance(e, _Stalled) else f"raised {type(e).__name__}: {e}"
            tb = "" if isinstance(e, _Stalled) else "".join(traceback.format_exception(e))
        else:
            why, tb = e, ""
        rows = range(self.n) if i is None else (i,)
        for j in rows:
            self.active[j] = False
        self.failures.append((t, i, why, tb))

    def new_failures(self) -> list[tuple[float, int | None, str, str]]:
        """The failures since the last call (to report once)."""
        out, self._reported = self.failures[self._reported:], len(self.failures)
        return out

    def failures_of(self, i: int) -> tuple[tuple[float, str], ...]:
        """(t, why) of each failure that took out vehicle i (a record's detector_failures)."""
        return tuple((t, why) for t, j, why, _ in self.failures if j is None or j == i)

    def after_period(self, cs: CoreState, t: float, diag: np.ndarray, flying: np.ndarray | None = None) -> None:
        """Period t flown (cs holds its measured state, specific force and commands, diag its
        injection): the plug-in's estimate into cs for the next period, or its failure,
        contained. flying: the vehicles still flying (a bad row of one that stopped is no failure)."""
        det = cs.det
        w_applied, self._w_last = self._w_last, cs.w_prev.copy()
        if not self.active.any():
            det[:, R_EXT] = 0.0
            return
        m = Measurements(float(t), self.dt, cs.x_prev.copy(), det[:, R_ACC:R_ACC + 3].copy(), w_applied,
                         self._w_last.copy(), diag[:, D_INJ:D_INJ + 6].copy())
        try:
            est = self._worker.call(RESET_BUDGET_S if self._first else self.budget_s, self.detector.update, m)
            self._first = False
            loss, iso, scale = self._checked(est)
        except Exception as e:
            self._fail(t, None, e)
            det[:, R_EXT] = 0.0
            return
        bad = ~np.isfinite(loss).all(axis=1)
        if scale is not None:
            bad |= ~np.isfinite(scale)
        if flying is not None:
            bad &= flying
        for i in np.flatnonzero(bad & self.active):
            self._fail(t, int(i), "returned a loss estimate that is not finite: "
                                  f"{np.array2string(loss[i], precision=3)}")
        on = self.active
        det[:, R_EXT] = on
        det[on, R_EXT_LOSS:R_EXT_LOSS + 4] = loss[on]
        det[on, R_EXT_ISO:R_EXT_ISO + 4] = iso[on]
        det[on, R_EXT_SCALE] = 0.0 if scale is None else scale[on]
        first = on & ~self._detected & iso.any(axis=1)
        det[first, R_EXT_T] = t
        self._detected |= first

    def _checked(self, est) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        try:
            loss = np.asarray(est.loss, dtype=float)
            iso = np.asarray(est.isolated, dtype=bool)
            scale = getattr(est, "thrust_scale", None)
            scale = None if scale is None else np.asarray(scale, dtype=float)
        except Exception as e:
            raise ValueError(f"returned {type(est).__name__}, not an Estimate ({e})") from None
        if loss.shape != (self.n, 4) or iso.shape != (self.n, 4) or (scale is not None and scale.shape != (self.n,)):
            raise ValueError(f"returned an estimate of shape loss {loss.shape}, isolated {iso.shape}"
                             + ("" if scale is None else f", thrust_scale {scale.shape}")
                             + f": expected ({self.n}, 4) and ({self.n},)")
        return loss, iso, scale

