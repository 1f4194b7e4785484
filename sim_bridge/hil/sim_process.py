"""aftc-sim: the plant simulator as a process, HIL link to the autopilot over UDP.

    aftc-sim --lockstep --fault 1:0.55@40
    aftc-sim --instance 1 --speedup 2 --start 0,0,5,0 --duration 60
    aftc-sim --lockstep --plant 6dof --sensors realistic --gps-outage 30:10

A thin asyncio shell around HilServer: one UDP socket (--bind, default 127.0.0.1 on
a free port) talking to the autopilot at --autopilot (default 127.0.0.1:4560+N).
Datagrams are handed to the server and its answers sent from inside the datagram
callback, with no task switch per message (lockstep speed depends on it); one timer
task sleeps until the server's next deadline. SIGINT / SIGTERM (or --duration) end
it with exit 0 and a one-line summary of the counters on stderr; bad arguments give
one line and exit 2, a socket that cannot be bound exit 1.

Choices: --start is in the paper's frame (x, y, z up in m, yaw psi in rad; z > 0
starts in the air); --noise-std takes per-group standard deviations of the measured
state, `pos=M,vel=MPS,att=RAD,rate=RADPS` (any subset, default no noise), seeded
by --noise-seed (default 0) so a noisy flight is reproducible. --gps-outage START:DURATION
(simulated s, repeatable) stops delivering HIL_GPS from START for DURATION (realistic
sensors only: with ideal ones there is no GPS to lose, refused). Addresses are IPv4,
resolved once at start.
"""
from __future__ import annotations

from firmware_py.startup_signals import exit_quietly_on_sigterm

exit_quietly_on_sigterm("aftc-sim", __name__)     # before the imports below (~1 s)

import argparse
import asyncio
import logging
import math
import signal
import socket
import sys
import time

import numpy as np

from firmware_py.airframe import load_airframe
from firmware_py.mavlink.ports import HIL_PORT, LOOPBACK, MAX_INSTANCE, sysid_of
from firmware_py.realtime import add_realtime_options, apply_realtime_options
from firmware_py.mavlink.udp import SPIN_S, add_hil_options, bound_socket, spin_receive
from sim_bridge.plant import world
from sim_bridge.plant.events import GpsOutage
from sim_bridge.plant.faults import MotorFault
from sim_bridge.hil.server import HilServer
from sim_bridge.plant.plant import NOISE_GROUPS, Plant, initial_state, noise_std

log = logging.getLogger("aftc-sim")


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:
        # One line, no usage block: the process is usually started by scripts.
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        sys.exit(2)


def _address(text: str) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or int(port) > 65535:
        raise argparse.ArgumentTypeError(f"expected HOST:PORT, got {text!r}")
    try:
        return socket.getaddrinfo(host, int(port), socket.AF_INET, socket.SOCK_DGRAM)[0][4]
    except socket.gaierror as error:
        raise argparse.ArgumentTypeError(f"cannot resolve {host!r}: {error.strerror}") from None


def _instance(text: str) -> int:
    if not text.isdigit() or int(text) > MAX_INSTANCE:
        raise argparse.ArgumentTypeError(f"expected an instance number 0-{MAX_INSTANCE}, got {text!r}")
    return int(text)


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {text!r}")
    return value


def _period_usec(text: str) -> int:
    rate = _positive(text)
    period = 1e6 / rate
    if not 10 <= rate <= 10000 or abs(period - round(period)) > 1e-6:
        raise argparse.ArgumentTypeError(
            f"rate must be in [10, 10000] Hz with a whole-µs period, got {text!r}")
    return round(period)


def _fault(text: str) -> MotorFault:
    try:
        return MotorFault.parse(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


def _gps_outage(text: str) -> GpsOutage:
    try:
        return GpsOutage.parse(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


def _noise(text: str) -> np.ndarray:
    groups = {}
    for item in text.split(","):
        name, sep, value = item.partition("=")
        if not sep or name.strip() not in NOISE_GROUPS:
            raise argparse.ArgumentTypeError(
                f"expected GROUP=STD,... with GROUP in {', '.join(NOISE_GROUPS)}, got {text!r}")
        try:
            groups[name.strip()] = float(value)
        except ValueError:
            raise argparse.ArgumentTypeError(f"noise std {name.strip()} is not a number: {value!r}") from None
    try:
        return noise_std(**groups)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


def _start(text: str) -> np.ndarray:
    try:
        values = [float(v) for v in text.split(",")]
        if len(values) != 4:
            raise ValueError(f"expected X,Y,Z,YAW (4 numbers), got {text!r}")
        return initial_state(*values)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


def _airframe(text: str):
    try:
        return load_airframe(text)
    except (ValueError, OSError) as error:
        raise argparse.ArgumentTypeError(str(error)) from None


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog="aftc-sim", description="Quadrotor plant simulator on the MAVLink HIL link.")
    p.add_argument("--instance", type=_instance, default=0, metavar="N",
                   help="vehicle instance: system id 1+N, autopilot HIL port 4560+N (default 0)")
    p.add_argument("--autopilot", type=_address, metavar="HOST:PORT",
                   help="where the autopilot listens (default 127.0.0.1:4560+N)")
    p.add_argument("--bind", type=_address, default=(LOOPBACK, 0), metavar="HOST:PORT",
                   help="local address (default 127.0.0.1:0, any free port)")
    clock = p.add_mutually_exclusive_group()
    clock.add_argument("--lockstep", action="store_true", help="step only when the autopilot answers")
    clock.add_argument("--speedup", type=_positive, default=1.0, metavar="X",
                       help="real time times X (default 1)")
    p.add_argument("--rate", type=_period_usec, default=2000, dest="period_usec", metavar="HZ",
                   help="plant period as a rate (default 500 Hz, 2 RK4 substeps each)")
    p.add_argument("--fault", type=_fault, action="append", default=[], metavar="SPEC",
                   help="scheduled motor fault MOTOR:LOSS@T[:loe|off|stuck], repeatable (e.g. 1:0.55@40)")
    p.add_argument("--gps-outage", type=_gps_outage, action="append", default=[], metavar="START:DURATION",
                   help="no HIL_GPS from START for DURATION simulated s, repeatable (realistic sensors)")
    p.add_argument("--noise-std", type=_noise, metavar="pos=M,vel=MPS,att=RAD,rate=RADPS",
                   help="measurement noise std per group (default none)")
    p.add_argument("--noise-seed", type=int, default=0, metavar="SEED", help="seed of the measurement noise (default 0)")
    p.add_argument("--start", type=_start, metavar="X,Y,Z,YAW",
                   help="initial position (m, z up) and yaw (rad), paper frame (default on the ground at 0)")
    p.add_argument("--duration", type=_positive, metavar="S", help="simulated seconds, then exit 0")
    p.add_argument("--airframe", type=_airframe, default="pelican",
                   help="airframe name or JSON file, the plant's truth (default pelican)")
    world.add_arguments(p)
    p.add_argument("--world-vehicle", type=_instance, default=0, metavar="I",
                   help="draw the airframe and the noise as vehicle I of a seeded batch (default 0)")
    add_hil_options(p)
    add_realtime_options(p)
    p.add_argument("--log-level", default="warning", choices=("debug", "info", "warning", "error"))
    return p


class _Link(asyncio.DatagramProtocol):
    """Feeds datagrams to the server and sends its answers from the same callback."""

    def __init__(self, server: HilServer, autopilot: tuple[str, int], stop: asyncio.Event):
        self.server, self.autopilot, self.stop = server, autopilot, stop
        self.loop = asyncio.get_running_loop()
        self.transport: asyncio.DatagramTransport | None = None
        self.wake = asyncio.Event()
        self.sleeping_until: float | None = None     # the timer task's deadline
        self.sock = None                              # raw socket for the lockstep fast path
        self.busy_s = 0.0                             # time spent answering (for the benchmark)
        self.spin_s = SPIN_S

    def connection_made(self, transport) -> None:
        self.transport = transport

    def datagram_received(self, data: bytes, addr) -> None:
        self._handle(data, addr)
        if self.server.lockstep and self.sock is not None:
            spin_receive(self.sock, self._handle, spin_s=self.spin_s)

    def _handle(self, data: bytes, addr) -> None:
        t0 = time.perf_counter()
        now = self.loop.time()
        self.server.receive_datagram(data, now)
        self.flush(now)
        self.busy_s += time.perf_counter() - t0
        # Wake the timer only if its deadline moved earlier: a later one it finds on
        # waking (handle_timer ignores early calls), which saves a task switch per message.
        deadline = self.server.get_timer()
        if deadline is not None and (self.sleeping_until is None or deadline < self.sleeping_until):
            self.wake.set()

    def error_received(self, exc: Exception) -> None:
        log.debug("socket error: %s", exc)

    def flush(self, now: float) -> None:
        send = self.sock.sendto if self.sock is not None else self.transport.sendto
        for datagram in self.server.datagrams_to_send(now):
            try:
                send(datagram, self.autopilot)
            except OSError as error:                  # e.g. the autopilot's port closed
                log.debug("send failed: %s", error)
        if self.server.done:
            self.stop.set()


async def _timer(server: HilServer, link: _Link) -> None:
    loop = asyncio.get_running_loop()
    while True:
        link.sleeping_until = server.get_timer()
        link.wake.clear()
        try:
            async with asyncio.timeout_at(link.sleeping_until):
                await link.wake.wait()
        except TimeoutError:
            now = loop.time()
            server.handle_timer(now)
            link.flush(now)


async def _serve(server: HilServer, bind: tuple[str, int], autopilot: tuple[str, int],
                 busy: list, spin_s: float = SPIN_S) -> str:
    """Run until a signal or the duration; returns why it stopped (busy[0]: time answering)."""
    loop = asyncio.get_running_loop()
    stop = asyncio.Event()
    why = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, lambda name=sig.name: (why.append(name), stop.set()))
    sock = bound_socket(bind)
    transport, link = await loop.create_datagram_endpoint(
        lambda: _Link(server, autopilot, stop), sock=sock)
    link.sock, link.spin_s = sock, spin_s
    try:
        host, port = transport.get_extra_info("sockname")[:2]
        log.info("sysid %d, %s, %s:%d -> %s:%d", server.sysid,
                 "lockstep" if server.lockstep else "real time", host, port, *autopilot)
        server.start(loop.time())
        link.flush(loop.time())
        async with asyncio.TaskGroup() as tg:
            timer = tg.create_task(_timer(server, link))
            await stop.wait()
            timer.cancel()
    finally:
        transport.close()
        busy.append(link.busy_s)
    return why[0] if why else "duration reached"


def main(argv: list[str] | None = None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=args.log_level.upper(), format="aftc-sim: %(levelname)s: %(message)s")
    sysid = sysid_of(args.instance)
    autopilot = args.autopilot or (LOOPBACK, HIL_PORT + args.instance)
    try:
        plant = Plant(args.airframe, x0=args.start, period_usec=args.period_usec, faults=args.fault,
                      noise=args.noise_std, noise_seed=args.noise_seed, world=world.from_args(args),
                      vehicle=args.world_vehicle, gps_outages=args.gps_outage)
        server = HilServer(plant, sysid, args.lockstep, speedup=args.speedup, duration_s=args.duration)
    except ValueError as error:
        parser.error(str(error))
    # Load the compiled kernel now, not on the first step (~0.4 s) with the clock running.
    Plant(args.airframe, world=plant.world).step(np.zeros(4))
    apply_realtime_options(args, "aftc-sim")
    busy: list = []
    try:
        why = asyncio.run(_serve(server, args.bind, autopilot, busy, args.hil_poll_us * 1e-6))
    except OSError as error:
        host, port = args.bind
        sys.stderr.write(f"aftc-sim: cannot open the HIL socket on {host}:{port}: {error.strerror}\n")
        return 1
    stats = server.stats()
    counts = ", ".join(f"{k} {v}" for k, v in stats.items() if k != "time_s")
    sys.stderr.write(f"aftc-sim: stopped ({why}) at t={stats['time_s']:.3f} s: {counts}, "
                     f"cpu {time.process_time():.2f} s, hil busy {busy[0] if busy else 0.0:.2f} s\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
