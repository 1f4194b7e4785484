"""Drive MAVProxy (the third-party ground station, from PyPI) as a subprocess.

MAVProxy reads its commands on stdin (its interactive shell: `input()` on a pipe;
--daemon and --non-interactive would stop it reading them) and prints to stdout; a
reader thread moves stdout lines to a queue, and every wait has a deadline. It runs
headless: only the modules a session needs are loaded (no console, map or other
window: --default-modules), HOME points inside the test's directory (no
~/.mavinit.scr, no ~/.mavproxy), DISPLAY is unset. Its telemetry log (--logfile: every
frame it received or sent, our AFTC_* ones too, timestamped) is flushed on every
packet (`set flushlogs 1`), so it is complete when MAVProxy exits. MAVLink 2 is
MAVProxy's default; it decodes with its `all` dialect and ignores ids it does not know.

Also: the QGC WPL 110 file that `wp load` reads, written from our MissionItems.
"""
from __future__ import annotations

import math
import os
import queue
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from firmware_py.mavlink.dialect import aftc

# Modules MAVProxy loads at start: the ones a session needs, none with a window.
MODULES = "wp,param,arm,mode,cmdlong,misc"


class MavproxyError(AssertionError):
    """A wait that ran out, with MAVProxy's recent output."""


class MavproxySession:
    def __init__(self, proc: subprocess.Popen, workdir: Path, tlog: Path):
        self.proc = proc
        self.workdir = workdir
        self.tlog = tlog
        self.lines: list[str] = []           # everything MAVProxy printed, prompts stripped
        self._read = 0                       # lines consumed by expect()
        self._queue: queue.Queue[str | None] = queue.Queue()
        self._reader = threading.Thread(target=self._pump, name="mavproxy-stdout", daemon=True)
        self._reader.start()

    def _pump(self) -> None:
        for line in self.proc.stdout:
            self._queue.put(line)
        self._queue.put(None)

    def _drain(self, timeout: float) -> bool:
        """Move what the reader has into self.lines; False once MAVProxy's stdout closed."""
        try:
            item = self._queue.get(timeout=max(0.0, timeout))
        except queue.Empty:
            return True
        while True:
            if item is None:
                return False
            # input() writes its prompt ("MAV> ", "<mode>> ") before each command it reads
            self.lines.append(re.sub(r"^(?:\S*> )+", "", item.rstrip("\r\n")))
            try:
                item = self._queue.get_nowait()
            except queue.Empty:
                return True

    def send(self, command: str) -> None:
        self.proc.stdin.write(command + "\n")
        self.proc.stdin.flush()

    def expect(self, pattern: str, timeout: float = 10.0, *, since: int | None = None) -> re.Match:
        """The first output line from `since` (default: after the last match) matching pattern."""
        rx = re.compile(pattern)
        pos = self._read if since is None else since
        deadline = time.monotonic() + timeout
        open_ = True
        while True:
            while pos < len(self.lines):
                m = rx.search(self.lines[pos])
                pos += 1
                if m:
                    self._read = pos
                    return m
            left = deadline - time.monotonic()
            if left <= 0 or not open_:
                break
            open_ = self._drain(min(left, 0.5))
        state = "running" if self.proc.poll() is None else f"exited {self.proc.returncode}"
        raise MavproxyError(f"MAVProxy ({state}) printed no line matching {pattern!r} in {timeout:g} s; "
                            "last lines:\n" + "\n".join(self.lines[-40:]))

    def command(self, command: str, pattern: str, timeout: float = 10.0) -> re.Match:
        """Send a command and wait for the line that answers it."""
        mark = self.mark()
        self.send(command)
        return self.expect(pattern, timeout, since=mark)

    def mark(self) -> int:
        """The output position now: expect(..., since=mark()) ignores what came before."""
        self._drain(0)
        return len(self.lines)

    def output(self) -> str:
        self._drain(0)
        return "\n".join(self.lines)

    def close(self, timeout: float = 10.0) -> int:
        """`exit`, then SIGTERM, then SIGKILL; returns the exit code."""
        p = self.proc
        if p.poll() is None:
            try:
                self.send("exit")
                p.stdin.close()
            except (BrokenPipeError, OSError, ValueError):
                pass
            try:
                p.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                p.send_signal(signal.SIGTERM)
                try:
                    p.wait(timeout=5)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait(timeout=5)
        self._reader.join(timeout=5)
        self._drain(0)
        return p.returncode


def mavproxy_command(master: str, sysid: int, workdir: Path, extra: tuple[str, ...] = ()) -> list[str]:
    return [sys.executable, "-u", "-m", "MAVProxy.mavproxy", f"--master={master}",
            f"--target-system={sysid}", "--source-system=255", "--cmd=set flushlogs 1",
            f"--state-basedir={workdir}", f"--logfile={workdir / 'mav.tlog'}",
            f"--default-modules={MODULES}", *extra]


def start_mavproxy(master: str, sysid: int, workdir: Path, extra: tuple[str, ...] = ()) -> MavproxySession:
    workdir.mkdir(parents=True, exist_ok=True)
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY", "MAVLINK09")}
    env.update(HOME=str(workdir), TERM="dumb", PYTHONUNBUFFERED="1", MPLBACKEND="Agg")
    proc = subprocess.Popen(mavproxy_command(master, sysid, workdir, extra), cwd=workdir, env=env,
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, bufsize=1, start_new_session=True)
    return MavproxySession(proc, workdir, workdir / "mav.tlog")


# ---- QGC WPL 110 ---------------------------------------------------------------------

def _latlon_field(value_e7: int) -> str:
    """degE7 as the decimal degrees MAVProxy turns back into exactly value_e7.

    MAVProxy sends MISSION_ITEM_INT with int(deg * 1e7), which truncates: 47.397742
    becomes 473977419. A quarter of a degE7 away from zero survives the truncation.
    """
    if value_e7 == 0:
        return "0"
    return f"{(value_e7 + math.copysign(0.25, value_e7)) / 1e7:.9f}"


def _number(value: float) -> str:
    return "nan" if math.isnan(value) else repr(float(value))


def wpl_text(items) -> str:
    """MissionItems as a QGC WPL 110 file, item 0 first: no ArduPilot home line.

    MAVProxy's `wp load` uploads the file's lines as they are (pymavlink's MAVWPLoader
    only renumbers them), and our vehicle flies from item 0, as PX4 does. The location
    of a command without one (DO_CHANGE_SPEED) is written as the integers it carries.
    """
    lines = ["QGC WPL 110"]
    for it in items:
        if it.frame == aftc.MAV_FRAME_MISSION:
            x, y = str(it.x), str(it.y)
        else:
            x, y = _latlon_field(it.x), _latlon_field(it.y)
        fields = [str(it.seq), str(it.current), str(it.frame), str(it.command),
                  *(_number(p) for p in (it.param1, it.param2, it.param3, it.param4)),
                  x, y, _number(it.z), str(it.autocontinue)]
        lines.append("\t".join(fields))
    return "\n".join(lines) + "\n"


def write_wpl(path: Path, items) -> Path:
    path.write_text(wpl_text(items))
    return path
