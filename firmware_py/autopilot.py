"""`aftc-autopilot`: the asyncio shell of the autopilot. It only moves bytes and time.

`Shell` reads the flags and the data directory (parameters, signing key and timestamp)
and starts the node; `NodeProtocol` runs it on three UDP endpoints (GCS, API, HIL), in
the manner of aioquic's asyncio protocol around its sans-I/O connection: the endpoints'
datagram callbacks feed the node, `flush` sends what it answers (ground-station frames
batched), and each task is a method, all in one TaskGroup: `service` sleeps until the
node's next deadline, `keep_signing_timestamp` stores the signing timestamp, and in real
time `control` runs the control loop scheduled on start + n * period, counting overruns,
never bursting to catch up. In lockstep there is no loop: each plant state is answered
inside the datagram callback (`hil_received`).
SIGINT / SIGTERM stop everything, the parameter file already being up to date
(written atomically on every change). While signing, the links' signing timestamp is
stored every SIGNING_SAVE_S and at exit, and a restart starts from the larger of it
and the clock (the spec's rule: a ground station that saw timestamps ahead of our
clock would otherwise refuse what we send after a restart).
"""
from __future__ import annotations

from firmware_py.startup_signals import exit_quietly_on_sigterm

exit_quietly_on_sigterm("aftc-autopilot", __name__)     # before the imports below (~1 s)

import argparse
import asyncio
import gc
import logging
import math
import os
import signal
import sys
import time
from pathlib import Path

from firmware_py.airframe import load_airframe
from firmware_py.core.config import load_gains
from firmware_py.errors import UserError
from firmware_py.fdi_plugin import load_detector
from firmware_py.files import write_atomic
from firmware_py.frames import Home
from firmware_py.mavlink import ports
from firmware_py.mavlink.link import Link, signing_key, signing_timestamp
from firmware_py.mavlink.params import ParamTable
from firmware_py.realtime import Ticker, add_realtime_options, apply_realtime_options
from firmware_py.mavlink.udp import add_hil_options, bound_socket, spin_receive
from firmware_py.node import COMPID, AutopilotNode, NodeConfig
from firmware_py.params.binding import gains_values
from firmware_py.params.cli import add_param_arguments, params_from_args
from firmware_py.params.declarations import PARAMS

log = logging.getLogger("aftc.autopilot")

BATCH_S = 0.005          # lockstep: longest a ground-station frame waits for company (wall)
BATCH_BYTES = 1400       # fits a loopback or Ethernet MTU
SIGNING_SAVE_S = 10.0    # wall: the signing timestamp is stored this often (spec: ≥ once a minute)


def _addr(text: str, flag: str) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    try:
        p = int(port)
    except ValueError:
        p = -1
    if not sep or not host or not 0 <= p <= 65535:
        raise UserError(f"{flag}: expected HOST:PORT, got {text!r}")
    return host, p


def _home(text: str) -> Home:
    try:
        lat, lon, alt = (float(v) for v in text.split(","))
        return Home(lat, lon, alt)
    except ValueError as err:
        raise UserError(f"--home: expected LAT,LON,ALT: {err}") from None


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):
        # One line, no usage block (UserError's contract); exit 2 as argparse does.
        self.exit(2, f"{self.prog}: error: {message}\n")


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = _Parser(prog="aftc-autopilot", description=__doc__.split("\n")[0])
    p.add_argument("--instance", type=int, default=0, help="N: sysid 1+N, ports offset by N")
    clock = p.add_mutually_exclusive_group()
    clock.add_argument("--lockstep", action="store_true", help="the plant's timestamps drive the clock")
    clock.add_argument("--speedup", type=float, default=1.0, help="real-time factor (default 1)")
    p.add_argument("--gcs", help="GCS address (default 127.0.0.1:14550)")
    p.add_argument("--gcs-bind", help="local GCS-link address (default 127.0.0.1:18570+N)")
    p.add_argument("--api", help="API client address, or 'none' (default 127.0.0.1:14540+N)")
    p.add_argument("--api-bind", help="local API-link address (default 127.0.0.1:14580+N)")
    p.add_argument("--hil-bind", help="HIL address the plant sends to (default 127.0.0.1:4560+N)")
    p.add_argument("--home", default="47.397742,8.545594,488.0", help="home LAT,LON,ALT_AMSL")
    p.add_argument("--airframe", default="pelican", help="bundled airframe or JSON file")
    p.add_argument("--gains", help="SMC gains: bundled name (default, table2) or JSON file; "
                                   "sets the SMC_* parameters")
    p.add_argument("--data-dir", help="where parameters and the signing key persist "
                                      "(default ~/.local/state/aftc-sitl/instance-N)")
    p.add_argument("--signing-key", help="MAVLink 2 signing key: 64 hex digits or a passphrase")
    p.add_argument("--fdi-plugin", metavar="SPEC",
                   help="a fault detector plug-in flown in place of the bundled one (MODULE:CLASS, "
                        "FILE.py:CLASS or bundled:METHOD; docs/fdi.md): the bundled FDI_METHOD runs beside "
                        "it and takes over if it raises, stalls or returns NaN")
    add_hil_options(p)
    add_realtime_options(p)
    p.add_argument("--poll-clock", action="store_true",
                   help="real time: poll the clock for the last 1.2 ms of each period instead of "
                        "sleeping to the deadline on a kernel timer: half a core, steadier "
                        "on a VM (what it does anyway off Linux)")
    p.add_argument("--log-level", default="WARNING", choices=("DEBUG", "INFO", "WARNING", "ERROR"))
    add_param_arguments(p)
    args = p.parse_args(argv)
    n = args.instance
    if not 0 <= n <= ports.MAX_INSTANCE:
        p.error(f"--instance must be within 0..{ports.MAX_INSTANCE}")
    if not (math.isfinite(args.speedup) and 0.01 <= args.speedup <= 100):
        p.error("--speedup must be within [0.01, 100]")
    return args


def _data_dir(args) -> Path:
    if args.data_dir:
        return Path(args.data_dir)
    base = os.environ.get("XDG_STATE_HOME") or Path.home() / ".local" / "state"
    return Path(base) / "aftc-sitl" / f"instance-{args.instance}"


class _Stop(Exception):
    """SIGINT or SIGTERM: raised inside the TaskGroup to end every task."""


class _GcsEndpoint(asyncio.DatagramProtocol):
    """A ground-station socket (the GCS or the API link): its datagrams to the node."""

    def __init__(self, protocol: NodeProtocol, link: Link):
        self.protocol, self.link = protocol, link
        self.errors = 0

    def datagram_received(self, data, addr):
        self.protocol.gcs_received(self.link, data, addr)

    def error_received(self, exc):       # e.g. ICMP port unreachable: nobody on 14550 yet
        self.errors += 1


class _HilEndpoint(asyncio.DatagramProtocol):
    """The plant's socket: its datagrams to the node."""

    def __init__(self, protocol: NodeProtocol):
        self.protocol = protocol
        self.errors = 0

    def datagram_received(self, data, addr):
        self.protocol.hil_received(data, addr)

    def error_received(self, exc):
        self.errors += 1


class NodeProtocol:
    """The node on its sockets, as aioquic's QuicConnectionProtocol is a sans-I/O connection
    on its transport: datagrams in (`gcs_received`, `hil_received`, called by the endpoints),
    the node's datagrams out (`flush`), and one coroutine per task (`service`, `control`,
    `keep_signing_timestamp`), which `serve` runs in one TaskGroup until SIGINT / SIGTERM."""

    def __init__(self, node: AutopilotNode, loop: asyncio.AbstractEventLoop, *, lockstep: bool,
                 speedup: float, poll_clock: bool, hil_poll_s: float, save_stamp):
        self.node, self.loop = node, loop
        self.lockstep, self.speedup = lockstep, speedup
        self.poll_clock, self.hil_poll_s = poll_clock, hil_poll_s
        self.save_stamp = save_stamp                # (links) -> None: stores the signing timestamp
        self.transports: dict[str, asyncio.DatagramTransport] = {}
        self.hil_sock = None                        # the HIL socket itself: sent on and polled directly
        # Ground-station frames are packed several to a datagram (as PX4 does; MAVLink
        # parsers take any number of frames per datagram). In lockstep they wait up to
        # BATCH_S of wall time: one datagram instead of one per frame spares a wake-up of
        # the ground station per frame, a large part of a lockstep period's cost.
        self.batches: dict = {}
        self.batch_age = loop.time()
        self.overruns = 0
        self.periods = 0
        self.hil_busy_s = 0.0           # time spent answering the plant (for the benchmark)
        self.lateness: list[float] = []

    # ---- sockets -----------------------------------------------------------------------------
    async def open(self, binds: list[tuple[Link, tuple[str, int]]]) -> None:
        """A socket bound for each link; UserError, every socket closed, if one cannot be."""
        try:
            for link, bind in binds:
                sock = bound_socket(bind)
                if link is self.node.hil:
                    self.hil_sock = sock
                    endpoint = _HilEndpoint(self)
                else:
                    endpoint = _GcsEndpoint(self, link)
                tr, _ = await self.loop.create_datagram_endpoint(lambda e=endpoint: e, sock=sock)
                self.transports[link.name] = tr
        except OSError as err:
            self.close()
            raise UserError(f"cannot bind {bind[0]}:{bind[1]}: {err.strerror}") from None

    def close(self) -> None:
        for tr in self.transports.values():
            tr.close()

    # ---- datagrams in ------------------------------------------------------------------------
    def gcs_received(self, link: Link, data: bytes, addr) -> None:
        self.node.receive_gcs(link, data, addr, self.loop.time())
        self.flush()

    def hil_received(self, data: bytes, addr) -> None:
        """A plant state, answered in this callback; in lockstep the socket is then polled for
        a few hundred µs for the next one (firmware_py/mavlink/udp.py)."""
        self._answer_plant(data, addr)
        if self.lockstep:
            spin_receive(self.hil_sock, self._answer_plant, spin_s=self.hil_poll_s)

    def _answer_plant(self, data: bytes, addr) -> None:
        t0 = time.perf_counter()
        node = self.node
        node.receive_hil(data, addr, self.loop.time())
        for link, frame, dest in node.answer_to_send():   # the plant steps meanwhile
            self._send(link, frame, dest)
        self.flush()
        self.hil_busy_s += time.perf_counter() - t0

    # ---- datagrams out -----------------------------------------------------------------------
    def _send(self, link: Link, data: bytes, dest) -> None:
        try:
            if link is self.node.hil:
                self.hil_sock.sendto(data, dest)
            else:
                self.transports[link.name].sendto(data, dest)
            link.stats.sent += 1
        except OSError:
            link.stats.send_errors += 1

    def flush(self, force: bool = False) -> None:
        """The node's datagrams: the plant's at once, the ground stations' into batches of at
        most BATCH_BYTES, sent now (real time, or force) or once BATCH_S old (lockstep)."""
        batches = self.batches
        for link, frame, dest in self.node.datagrams_to_send():
            if link is self.node.hil:
                self._send(link, frame, dest)
                continue
            key = (link, dest)
            buf = batches.get(key)
            if buf is not None and len(buf) + len(frame) > BATCH_BYTES:
                self._send(link, bytes(buf), dest)
                buf = None
            if buf is None:
                batches[key] = bytearray(frame)
            else:
                buf += frame
        now = self.loop.time()
        if batches and (force or not self.lockstep or now - self.batch_age >= BATCH_S):
            for (link, dest), buf in batches.items():
                self._send(link, bytes(buf), dest)
            batches.clear()
            self.batch_age = now

    # ---- tasks -------------------------------------------------------------------------------
    async def service(self) -> None:
        """The node's timers (protocols, failsafes, streams), at its next deadline."""
        loop, node = self.loop, self.node
        while True:
            await asyncio.sleep(max(0.0, node.get_timer(loop.time()) - loop.time()))
            node.service(loop.time())
            self.flush(force=True)

    async def keep_signing_timestamp(self) -> None:
        while True:
            await asyncio.sleep(SIGNING_SAVE_S)
            self.save_stamp(self.node.links)

    async def control(self) -> None:
        """Real time: a control period at start + n * period; missed ones counted, never burst."""
        ticker = Ticker(self.node.dt / self.speedup, self.loop.time(), use_timerfd=not self.poll_clock)
        log.info("control loop at %.0f Hz on a %s ticker", 1 / ticker.period, ticker.kind)
        try:
            while True:
                late, due = await ticker.wait()
                self.overruns += due - 1          # missed whole periods: skipped, never burst
                self.periods += 1
                if len(self.lateness) < 1_000_000:
                    self.lateness.append(late)
                self.node.tick(self.loop.time())
                self.flush()
        finally:
            ticker.close()

    async def serve(self) -> None:
        """The tasks in one TaskGroup until SIGINT or SIGTERM, then the sockets closed and the
        signing timestamp stored. Only the stop is caught: a task's error and a cancellation
        propagate."""
        stop = asyncio.Event()
        for sig in (signal.SIGINT, signal.SIGTERM):
            self.loop.add_signal_handler(sig, stop.set)
        try:
            async with asyncio.TaskGroup() as tg:
                tg.create_task(self.service())
                tg.create_task(self.keep_signing_timestamp())
                if not self.lockstep:
                    tg.create_task(self.control())
                await stop.wait()
                raise _Stop
        except* _Stop:
            pass
        finally:
            self.close()
            self.save_stamp(self.node.links)


class Shell:
    def __init__(self, args):
        self.args = args
        n = args.instance
        self.sysid = ports.sysid_of(n)
        self.lockstep = args.lockstep
        self.speedup = 1.0 if args.lockstep else args.speedup
        lo = ports.LOOPBACK
        self.gcs_peer = _addr(args.gcs, "--gcs") if args.gcs else (lo, ports.GCS_PORT)
        self.gcs_bind = _addr(args.gcs_bind, "--gcs-bind") if args.gcs_bind else (lo, ports.LOCAL_GCS_PORT + n)
        self.api_peer = None if args.api == "none" else (
            _addr(args.api, "--api") if args.api else (lo, ports.API_PORT + n))
        self.api_bind = _addr(args.api_bind, "--api-bind") if args.api_bind else (lo, ports.LOCAL_API_PORT + n)
        self.hil_bind = _addr(args.hil_bind, "--hil-bind") if args.hil_bind else (lo, ports.HIL_PORT + n)
        self.home = _home(args.home)
        try:
            self.airframe = load_airframe(args.airframe)
        except (OSError, ValueError) as err:
            raise UserError(f"--airframe: {err}") from None
        try:
            self.detector = load_detector(args.fdi_plugin) if args.fdi_plugin else None
        except ValueError as err:
            raise UserError(f"--fdi-plugin: {err}") from None
        self.data_dir = _data_dir(args)
        self.params_path = self.data_dir / "params.json"
        self.key_path = self.data_dir / "signing_key"
        self.stamp_path = self.data_dir / "signing_timestamp"
        self._stamp_saved = 0
        self.table = ParamTable(PARAMS)
        for warning in self.table.load(self.params_path):
            log.warning("%s", warning)
        if args.gains:
            try:
                values = gains_values(load_gains(args.gains))
            except (OSError, ValueError, TypeError) as err:     # TypeError: JSON of the wrong shape
                raise UserError(f"--gains: {err}") from None
            for name, value in values.items():
                if (reason := self.table.set(name, value)) is not None:
                    raise UserError(f"--gains: {name} = {value}: {reason}")
        errors = params_from_args(args, self.table)
        if errors:
            raise UserError(errors[0])
        key = None
        if args.signing_key:
            try:
                key = signing_key(args.signing_key)
            except ValueError as err:
                raise UserError(f"--signing-key: {err}") from None
        elif self.key_path.exists():
            try:
                key = bytes.fromhex(self.key_path.read_text().strip())
            except ValueError:
                log.warning("%s: not a hex key, ignored", self.key_path)
        self.key = key
        self.node: AutopilotNode | None = None
        self.protocol: NodeProtocol | None = None

    def _save_params(self) -> None:
        try:
            self.table.save(self.params_path)
        except OSError as err:
            log.error("cannot save parameters to %s: %s", self.params_path, err)

    def _save_key(self, key: bytes | None) -> None:
        try:
            if key is None:
                self.key_path.unlink(missing_ok=True)
            else:
                write_atomic(self.key_path, key.hex() + "\n")
        except OSError as err:
            log.error("cannot save the signing key: %s", err)

    def _stored_stamp(self) -> int:
        try:
            return int(self.stamp_path.read_text().strip())
        except FileNotFoundError:
            return 0
        except (OSError, ValueError) as err:
            log.warning("%s: unreadable signing timestamp, the clock's used (%s)", self.stamp_path, err)
            return 0

    def _save_stamp(self, links: list[Link]) -> None:
        stamp = max(link.signing_timestamp for link in links)
        if stamp <= self._stamp_saved:
            return
        try:
            write_atomic(self.stamp_path, f"{stamp}\n")
            self._stamp_saved = stamp
        except OSError as err:
            log.error("cannot save the signing timestamp: %s", err)

    async def run(self) -> None:
        loop = asyncio.get_running_loop()
        self.data_dir.mkdir(parents=True, exist_ok=True)
        node = self._start_node(loop)
        protocol = NodeProtocol(node, loop, lockstep=self.lockstep, speedup=self.speedup,
                                poll_clock=self.args.poll_clock, hil_poll_s=self.args.hil_poll_us * 1e-6,
                                save_stamp=self._save_stamp)
        self.node, self.protocol = node, protocol
        binds = [(link, bind) for link, bind in zip(node.links, (self.gcs_bind, self.api_bind))]
        await protocol.open(binds + [(node.hil, self.hil_bind)])
        log.info("sysid %d: GCS %s:%d, HIL %s:%d, %s", self.sysid, *self.gcs_bind, *self.hil_bind,
                 "lockstep" if self.lockstep else f"real time x{self.speedup:g}")
        await protocol.serve()

    def _start_node(self, loop: asyncio.AbstractEventLoop) -> AutopilotNode:
        """The node on its links, signing from the stored timestamp, its kernels loaded."""
        gcs = Link("gcs", self.sysid, COMPID, 0, self.gcs_peer)
        links = [gcs]
        if self.api_peer is not None:
            links.append(Link("api", self.sysid, COMPID, 1, self.api_peer))
        hil = Link("hil", self.sysid, COMPID, 2, None)
        stamp = max(signing_timestamp(time.time()), self._stored_stamp())
        for link in links:
            link.set_key(self.key, stamp)
        node = AutopilotNode(NodeConfig(self.sysid, self.lockstep, self.airframe, self.home, self.speedup,
                                        self.detector),
                             self.table, links, hil, loop.time(), time.time())
        node.vehicle.warm_up()             # compiled kernels loaded before the clock starts
        gc.freeze()                        # start-up objects out of the collector's way: shorter pauses
        apply_realtime_options(self.args, "aftc-autopilot")
        node.on_params_changed = self._save_params
        node.on_signing_key = self._save_key
        return node

    def summary(self) -> str:
        node, p = self.node, self.protocol
        if node is None:
            return "aftc-autopilot: not started"
        parts = [f"periods {node.ticks}", f"states {node.stats['states']}",
                 f"cpu {time.process_time():.2f} s", f"hil busy {p.hil_busy_s:.2f} s"]
        if not self.lockstep and p.lateness:
            late = sorted(p.lateness)
            pct = lambda q: 1e3 * late[int(q * (len(late) - 1))]
            parts.append(f"overruns {p.overruns} of {p.periods + p.overruns} periods, lateness "
                         f"p50 {pct(0.5):.3f} p99 {pct(0.99):.3f} max {1e3 * late[-1]:.3f} ms")
        for link in node.links + [node.hil]:
            s = link.stats
            # On the HIL link the node counts unusable states (NaN, wrong frames) and frames
            # from anyone but our plant itself: they belong in the link's bad / foreign.
            hil = link is node.hil
            bad = s.bad_frames + (node.stats["bad_states"] if hil else 0)
            foreign = s.not_for_us + (node.stats["foreign"] if hil else 0)
            signing = [f"{reason} {n}" for reason, n in sorted(s.refused.items())]
            if s.accepted_unsigned:
                signing.append(f"unsigned let through {s.accepted_unsigned}")
            parts.append(f"{link.name}: rx {s.received} tx {s.sent} bad {bad} "
                         f"badsig {s.bad_signature} unknown {s.unknown_ids} foreign {foreign}"
                         + (f" ({'; '.join(signing)})" if signing else ""))
        return "aftc-autopilot: " + ", ".join(parts)


class _Terminated(SystemExit):
    """SIGTERM before the event loop's handler is in place. Not a KeyboardInterrupt: CPython's
    flag for an unhandled one (_Py_UnhandledKeyboardInterrupt) is set by any code object run
    through PyRun_* that it crosses, even when Python then catches it, and the process exits
    by SIGINT (status -2) after main has returned 0: seen under load, SIGTERM 1.0-1.6 s in.
    A SystemExit, because asyncio re-raises only those two from a callback or a task step:
    any other exception raised in a callback (a datagram endpoint's connection_made) is
    logged and swallowed, and the process served on with its SIGTERM lost (seen: hung).
    Raised inside a C extension's module initialisation it comes back as another exception
    (numba's: "ImportError: initialization failed"), so the handler also leaves a flag."""


_terminated = False


def _interrupt(signum, frame):
    global _terminated
    _terminated = True
    raise _Terminated


def main(argv: list[str] | None = None) -> int:
    signal.signal(signal.SIGTERM, _interrupt)
    shell = None
    try:
        args = parse_args(argv)
        logging.basicConfig(level=args.log_level, format="%(name)s: %(message)s")
        shell = Shell(args)
        asyncio.run(shell.run())
    except UserError as err:
        print(f"aftc-autopilot: {err}", file=sys.stderr)
        return 2
    except (KeyboardInterrupt, _Terminated):
        pass
    except BaseException:
        if not _terminated:     # not what a SIGTERM turned into: a real failure
            raise
    print(shell.summary() if shell is not None else "aftc-autopilot: stopped before starting",
          file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
