"""UDP plumbing shared by the process shells: bound sockets and the lockstep fast path.

Why the fast path: on these (virtual, shared) machines a process woken from epoll by
a datagram pays ~100 us, a blocking recv ~30 us, a poll that finds the datagram
already there ~2 us; and asyncio adds its own ~70 us per wake-up. In lockstep each
side answers the other within ~50 us, so after sending, a shell polls its HIL socket
for up to SPIN_S (1 ms) before returning to the event loop: a 100 s flight then takes
seconds instead of tens of seconds. The burst is bounded (MAX_BURST datagrams) so
ground-station traffic, timers and signals are served every few milliseconds.
"""
from __future__ import annotations

import argparse
import math
import os
import socket
import time
from collections.abc import Callable

SPIN_S = 1e-3
# --hil-poll-us's default where the environment sets none: a test suite that runs several
# vehicles at once sets it to 0 for every process it starts (tests/conftest.py).
POLL_ENV = "AFTC_HIL_POLL_US"
MAX_BURST = 40
RECV_SIZE = 65535


def bound_socket(addr: tuple[str, int]) -> socket.socket:
    """A non-blocking UDP socket bound to addr (OSError if the port is taken)."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.setblocking(False)
        sock.bind(addr)
    except OSError:
        sock.close()
        raise
    return sock


def spin_receive(sock: socket.socket, handle: Callable[[bytes, tuple], None],
                 spin_s: float = SPIN_S, max_burst: int = MAX_BURST) -> int:
    """Poll sock for the partner's next datagrams, handling each; returns how many."""
    clock = time.perf_counter
    handled = 0
    while handled < max_burst:
        t0 = clock()
        while True:
            try:
                data, addr = sock.recvfrom(RECV_SIZE)
                break
            except (BlockingIOError, InterruptedError):
                if clock() - t0 > spin_s:
                    return handled
            except OSError:              # e.g. ICMP port unreachable surfaced here
                return handled
        handle(data, addr)
        handled += 1
    return handled


def _poll_us(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (math.isfinite(v) and 0 <= v <= 100_000):
        raise argparse.ArgumentTypeError("must be within [0, 100000] us")
    return v


def add_hil_options(p: argparse.ArgumentParser) -> None:
    """The HIL-link option both process shells take (--hil-poll-us)."""
    default = os.environ.get(POLL_ENV)
    p.add_argument("--hil-poll-us", type=_poll_us, metavar="US",
                   default=SPIN_S * 1e6 if default is None else default,
                   help="lockstep: poll the HIL socket this long after sending (0: never; "
                        "use 0 when more SITL processes run than there are cores; default "
                        f"{SPIN_S * 1e6:g}, or ${POLL_ENV})")
