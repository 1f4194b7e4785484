"""Real-time scheduling for the process shells: a fixed-rate ticker, CPU pinning, SCHED_FIFO.

The ticker is the autopilot's clock in real time: periods at start + n * period, each
answered once, late ones counted and skipped, never burst through. On Linux it is a
periodic timerfd that the event loop waits on like a socket: the kernel's hrtimer wakes
the loop TIMER_LEAD_S before each deadline (its wake-up takes 40-90 us here) and the
ticker polls the clock for the rest, so the process sleeps for most of the period.
Elsewhere, or when asked (use_timerfd=False, the autopilot's --poll-clock), it sleeps to
POLL_MARGIN_S short of the deadline (the event loop's selector sleeps in whole milliseconds,
rounded up) and polls for the rest, which keeps a core about half busy at 500 Hz. For a
process with a core to itself that buys steadier figures on a virtual machine, whose host
wakes a sleeping vCPU late more often than it preempts a running one (docs/performance.md:
1.8x the machine's own floor against 2.0x, median of 7 and 11 runs).
"""
from __future__ import annotations

import argparse
import asyncio
import ctypes
import ctypes.util
import logging
import os
import struct
import sys

RT_PRIORITY = 10          # SCHED_FIFO priority, low among real-time ones (kernel threads: 50)
MCL_CURRENT, MCL_FUTURE = 1, 2                    # <sys/mman.h>
CLOCK_MONOTONIC, TFD_TIMER_ABSTIME = 1, 1         # <time.h>, <sys/timerfd.h>
TIMER_LEAD_S = 0.2e-3     # timerfd: expire this early, poll the clock for the rest (p99 wake-up)
POLL_MARGIN_S = 1.2e-3    # otherwise: wake this early (the selector's ms rounding + wake-up)


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


class _Itimerspec(ctypes.Structure):
    _fields_ = [("it_interval", _Timespec), ("it_value", _Timespec)]


def _timespec(t: float) -> _Timespec:
    sec = int(t)
    return _Timespec(sec, min(999_999_999, int(round((t - sec) * 1e9))))


def _libc():
    return ctypes.CDLL(ctypes.util.find_library("c") or None, use_errno=True)


def _periodic_timerfd(start: float, period: float) -> int | None:
    """A non-blocking timerfd expiring at start + n * period (n >= 1) on CLOCK_MONOTONIC,
    the clock of time.monotonic() and of the asyncio loop; None where there is none."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        libc = _libc()
        fd = libc.timerfd_create(CLOCK_MONOTONIC, os.O_NONBLOCK | os.O_CLOEXEC)
    except (OSError, AttributeError):
        return None
    if fd < 0:
        return None
    spec = _Itimerspec(_timespec(period), _timespec(start + period))
    if libc.timerfd_settime(fd, TFD_TIMER_ABSTIME, ctypes.byref(spec), None) != 0:
        os.close(fd)
        return None
    return fd


class Ticker:
    """The periods of start + n * period on an asyncio loop's clock (time.monotonic).

    `await wait()` returns (lateness, due): how long after its deadline the first period
    not yet answered is being answered, and how many deadlines have passed since the last
    answer (1 on time; more after a stall: the caller answers once and counts the rest as
    overruns). use_timerfd=False forces the polling ticker (tests, other systems)."""

    def __init__(self, period: float, start: float, use_timerfd: bool = True):
        if not period > 0:
            raise ValueError(f"period must be > 0, got {period}")
        self.period, self.start = period, start
        self.n = 0                                   # periods answered or skipped so far
        self.loop = asyncio.get_running_loop()
        self.fd = _periodic_timerfd(start - TIMER_LEAD_S, period) if use_timerfd else None
        self._expired = 0                            # the timer's expiries so far
        self._waiter: asyncio.Future | None = None
        if self.fd is not None:
            self.loop.add_reader(self.fd, self._on_expiry)

    @property
    def kind(self) -> str:
        return "timerfd" if self.fd is not None else "sleep-and-poll"

    def _on_expiry(self) -> None:
        try:
            self._expired += struct.unpack("=Q", os.read(self.fd, 8))[0]
        except (BlockingIOError, InterruptedError):
            return
        if self._waiter is not None and not self._waiter.done():
            self._waiter.set_result(None)

    async def wait(self) -> tuple[float, int]:
        target = self.start + (self.n + 1) * self.period
        if self.fd is not None:
            # The timer has expired once per deadline, TIMER_LEAD_S ahead of it: wait for the
            # expiry of this period's deadline (after a stall it may have come already).
            while self._expired <= self.n:
                self._waiter = self.loop.create_future()
                try:
                    await self._waiter
                finally:
                    self._waiter = None
        else:
            delay = target - self.loop.time() - POLL_MARGIN_S
            if delay > 0:
                await asyncio.sleep(delay)
        while self.loop.time() < target:     # the last TIMER_LEAD_S (or POLL_MARGIN_S)
            pass
        now = self.loop.time()
        due = 1 + int((now - target) / self.period)
        self.n += due
        return now - target, due

    def close(self) -> None:
        if self.fd is not None:
            self.loop.remove_reader(self.fd)
            os.close(self.fd)
            self.fd = None


def set_realtime_priority(name: str) -> bool:
    """SCHED_FIFO for this process, its memory locked in RAM. False, with a warning, where
    the OS refuses. Locking matters as much as the priority: an interpreter touches far more
    pages than a C loop, and a page reclaimed and faulted back in stalls a period by
    milliseconds (ArduPilot's Linux scheduler locks its memory for the same reason)."""
    log = logging.getLogger(name)
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(RT_PRIORITY))
    except (AttributeError, PermissionError, OSError) as err:
        log.warning("real-time priority refused (%s); running without", err)
        return False
    try:
        libc = _libc()
        if libc.mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
            log.warning("memory not locked (%s)", os.strerror(ctypes.get_errno()))
    except (OSError, AttributeError) as err:
        log.warning("memory not locked (%s)", err)
    return True


def pin_to_cpu(cpu: int, name: str) -> bool:
    """Run this process on one CPU only: a real-time loop left free to migrate between the
    cores of a shared VM misses more deadlines. False, with a warning, where it cannot."""
    try:
        os.sched_setaffinity(0, {cpu})
        return True
    except (AttributeError, OSError, ValueError) as err:
        logging.getLogger(name).warning("cannot pin to CPU %d (%s); running unpinned", cpu, err)
        return False


def apply_realtime_options(args: argparse.Namespace, name: str) -> None:
    """--cpu and --rt-priority, in real time only: a lockstep pair polls each other's
    answers, and a real-time priority on one would starve the other."""
    if args.lockstep:
        return
    if args.cpu is not None:
        pin_to_cpu(args.cpu, name)
    if args.rt_priority:
        set_realtime_priority(name)


def usable_cpus() -> list[int]:
    """The CPUs this process may run on, in order (all of them where the OS cannot say)."""
    if hasattr(os, "sched_getaffinity"):
        return sorted(os.sched_getaffinity(0))
    return list(range(os.cpu_count() or 1))


def _cpu(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a CPU number: {text!r}") from None
    cpus = usable_cpus()
    if v not in cpus:
        raise argparse.ArgumentTypeError(f"CPU {v} is not available (have {cpus})")
    return v


def add_realtime_options(p: argparse.ArgumentParser) -> None:
    """The real-time scheduling options both process shells take (--rt-priority, --cpu)."""
    p.add_argument("--rt-priority", action="store_true",
                   help="real time: run under SCHED_FIFO with memory locked (as PX4 and "
                        "ArduPilot on Linux), if the OS allows it")
    p.add_argument("--cpu", type=_cpu, default=None, metavar="N",
                   help="real time: run on CPU N only (as ArduPilot's --cpu-affinity); give "
                        "the autopilot and the plant different CPUs")
