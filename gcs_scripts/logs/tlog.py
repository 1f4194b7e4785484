"""MAVLink telemetry logs (.tlog): a crash-safe writer, a reader, and a recorder for a
pymavlink connection.

Format (what pymavlink's ``mavutil.mavlogfile`` reads, hence mavlogdump.py, MAVExplorer,
MAVProxy and QGroundControl): records back to back, no file header, each

    8-byte big-endian unsigned wall-clock time in us since the Unix epoch
    one whole MAVLink frame (v1 or v2, with its signature if signed) as on the wire

The two low bits of the timestamp carry a link number (``mavlogfile`` exposes them as
``msg._link``). As MAVProxy does, received frames are link 0 and frames we sent link 3.
The wall timestamps only say when a frame arrived: the flight's own (simulated) time is
in the messages' time fields (see ``log_series``).

Choices:
- Appended as frames arrive into an in-memory buffer, handed to the OS (os.write) when
  ``flush_interval_s`` (0.25 s) has passed at a write, when 64 KiB are pending, every
  ``flush_interval_s`` by a daemon thread while writes pause, and on close. A SIGKILL
  loses at most the last interval: what reached the OS survives the process (no fsync:
  a power cut is not a crash we guard against). A record is only ever handed over whole,
  so a log ends on a record boundary unless the kill lands inside os.write itself; the
  reader ignores a truncated last record either way.
- ``Recorder`` sits beside a mavutil connection rather than owning it: the connection's
  ``message_hooks`` see every frame parsed, whoever calls recv_match, and the frame
  recorded is ``msg.get_msgbuf()``, the exact bytes received (pymavlink keeps the raw
  buffer, trimmed MAVLink 2 payloads and signatures included). mavutil's own ``logfile``
  is not used: ``mavudp.recv_msg`` never writes it. ``logfile_raw`` would hold bytes
  without frame boundaries or times. Frames pymavlink rejects (bad CRC, bad signature on
  a signing link) arrive as BAD_DATA and are not recorded, as MAVProxy does not. Frames
  of ids the dialect lacks are recorded (as MAVLink_unknown, raw bytes intact).
- What we send is recorded too (link 3) through the MAVLink object's send callback,
  chained with any callback already there, so the log shows the commands of the flight.
"""
from __future__ import annotations

import math
import os
import struct
import threading
import time
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path

TIMESTAMP = struct.Struct(">Q")
LINK_RECEIVED = 0
LINK_SENT = 3                     # MAVProxy's number for what it sends itself
FLUSH_INTERVAL_S = 0.25           # the brief asks for <= 0.5 s
FLUSH_BYTES = 64 * 1024

MARKER_V1, MARKER_V2 = 0xFE, 0xFD
_SIGNED = 0x01                    # MAVLINK_IFLAG_SIGNED
_SIGNATURE_LEN = 13
_RESYNC_WINDOW_S = 3 * 24 * 3600  # as mavlogfile.scan_timestamp: a timestamp this near the last is plausible


def frame_length(buf, i: int = 0) -> int | None:
    """Length of the MAVLink frame starting at buf[i], None if buf[i] is no frame marker
    or the header is cut short."""
    if i >= len(buf):
        return None
    marker = buf[i]
    if marker == MARKER_V2:
        if i + 3 > len(buf):
            return None
        return 12 + buf[i + 1] + (_SIGNATURE_LEN if buf[i + 2] & _SIGNED else 0)
    if marker == MARKER_V1:
        if i + 2 > len(buf):
            return None
        return 8 + buf[i + 1]
    return None


class TlogWriter:
    """Appends timestamped frames to a .tlog; thread-safe; see the module doc for flushing."""

    def __init__(self, path: str | os.PathLike[str], *, append: bool = False,
                 flush_interval_s: float = FLUSH_INTERVAL_S, clock=time.time) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        flags = os.O_WRONLY | os.O_CREAT | (os.O_APPEND if append else os.O_TRUNC)
        self._fd: int | None = os.open(self.path, flags, 0o644)
        self._clock = clock
        self._interval = flush_interval_s
        self._buf = bytearray()
        self._lock = threading.Lock()
        self._last_flush = time.monotonic()
        self.frames = 0
        self.bytes = 0
        self._closed = threading.Event()
        # Flushes what a burst left behind when nothing else is written for a while.
        self._thread = threading.Thread(target=self._flusher, name=f"tlog-flush {self.path.name}",
                                        daemon=True)
        self._thread.start()

    def write_frame(self, frame, *, t_wall: float | None = None, link: int = LINK_RECEIVED) -> None:
        """Append one frame, stamped t_wall (Unix s; now by default) and link 0-3."""
        usec = int((self._clock() if t_wall is None else t_wall) * 1e6)
        record = TIMESTAMP.pack(((usec & ~3) | (link & 3)) & 0xFFFFFFFFFFFFFFFF) + bytes(frame)
        with self._lock:
            if self._fd is None:
                raise ValueError(f"{self.path}: write to a closed tlog")
            self._buf += record
            self.frames += 1
            self.bytes += len(record)
            if len(self._buf) >= FLUSH_BYTES or time.monotonic() - self._last_flush >= self._interval:
                self._flush_locked()

    def flush(self) -> None:
        with self._lock:
            self._flush_locked()

    def _flush_locked(self) -> None:
        self._last_flush = time.monotonic()
        if not self._buf or self._fd is None:
            return
        view = memoryview(self._buf)
        try:
            while view:                      # os.write may write less than asked
                view = view[os.write(self._fd, view):]
        finally:
            view.release()
        self._buf.clear()

    def _flusher(self) -> None:
        while not self._closed.wait(self._interval):
            with self._lock:
                if self._buf and time.monotonic() - self._last_flush >= self._interval:
                    self._flush_locked()

    def close(self) -> None:
        """Flush and close; idempotent."""
        with self._lock:
            if self._fd is None:
                return
            try:
                self._flush_locked()
            finally:
                os.close(self._fd)
                self._fd = None
        self._closed.set()
        if threading.current_thread() is not self._thread:
            self._thread.join(timeout=1.0)

    @property
    def closed(self) -> bool:
        return self._fd is None

    def __enter__(self) -> TlogWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


@dataclass(frozen=True)
class Record:
    t_wall: float            # Unix s, the link bits cleared
    link: int                # 0-3
    frame: bytes             # one MAVLink frame


def iter_records(path: str | os.PathLike[str]) -> Iterator[Record]:
    """The records of a .tlog in file order.

    A truncated last record (a killed writer) ends the iteration. Bytes that do not
    start a record (corruption) are skipped until a frame marker follows a timestamp
    within 3 days of the last good one, mavlogfile's rule, so one bad record does not
    lose the rest. Frames are not checked here (CRCs need the dialect): see messages().
    """
    for _, rec in _scan(Path(path).read_bytes()):
        yield rec


def _scan(data: bytes) -> Iterator[tuple[int, Record]]:
    i, n, last_t = 0, len(data), None
    while i + 8 < n:
        (stamp,) = TIMESTAMP.unpack_from(data, i)
        t = (stamp & ~3) * 1e-6
        length = frame_length(data, i + 8)
        plausible = last_t is None or abs(t - last_t) <= _RESYNC_WINDOW_S
        if length is None or not plausible:
            i += 1
            continue
        if i + 8 + length > n:
            return                            # truncated tail
        yield i, Record(t, stamp & 3, data[i + 8:i + 8 + length])
        last_t = t
        i += 8 + length


def messages(path: str | os.PathLike[str], *, dialect=None, bad: list | None = None,
             types: frozenset[str] | None = None):
    """Decoded messages of a .tlog in file order, each with ``_timestamp`` (wall s) and
    ``_link`` set as mavlogfile sets them. dialect: a pymavlink module (default: ours,
    common + development + aftc). Frames that fail to decode (CRC, length) are skipped
    and appended to `bad` if given; unknown ids come as MAVLink_unknown (UNKNOWN_<id>).
    types: only messages of these names, the others skipped by their header's id without
    being decoded (a reader that needs a few kinds of a long log: decoding is most of the
    time)."""
    if dialect is None:
        from firmware_py.mavlink.dialect import aftc as dialect
    mav = dialect.MAVLink(None)
    wanted = None if types is None else {i for i, cls in dialect.mavlink_map.items() if cls.msgname in types}
    for rec in iter_records(path):
        if wanted is not None and _msgid(rec.frame) not in wanted:
            continue
        try:
            msg = mav.decode(bytearray(rec.frame))
        except dialect.MAVError as e:
            if bad is not None:
                bad.append((rec, e.message))
            continue
        msg._timestamp = rec.t_wall
        msg._link = rec.link
        yield msg


def _msgid(frame: bytes) -> int:
    """The message id in a frame's header (MAVLink 2: 24 bits at 7; 1: a byte at 5)."""
    if frame[0] == 0xFD:
        return frame[7] | frame[8] << 8 | frame[9] << 16
    return frame[5]


def is_tlog(path: str | os.PathLike[str], probe: int = 64) -> bool:
    """True if the file reads as a .tlog: a record at offset 0 and, of its first 64 KiB,
    at least half in records (one corrupt record is allowed; random bytes essentially
    never resynchronise, as a timestamp must fall within 3 days of the last)."""
    try:
        with Path(path).open("rb") as f:
            data = f.read(64 * 1024)
    except OSError:
        return False
    found = []
    for offset, rec in _scan(data):
        found.append((offset, 8 + len(rec.frame)))
        if len(found) >= probe:
            break
    if not found or found[0][0] != 0:
        return False
    end = found[-1][0] + found[-1][1]
    return sum(size for _, size in found) >= 0.5 * end


# ------------------------------------------------------------------------ recording

class Recorder:
    """Records everything a mavutil connection receives (and sends) to a .tlog.

    Sits beside the connection: frames are recorded as the application's own recv_msg /
    recv_match calls parse them, so something must keep reading (``pump`` does, when
    nothing else does). Use as a context manager, or call close() (detaches, flushes).
    """

    def __init__(self, conn, path: str | os.PathLike[str], *, record_sent: bool = True,
                 append: bool = False) -> None:
        self.conn = conn
        self.writer = TlogWriter(path, append=append)
        self.path = self.writer.path
        self.received = 0
        self.sent = 0
        conn.message_hooks.append(self._on_received)
        self._previous_send = None
        if record_sent:
            mav = conn.mav
            self._previous_send = (mav.send_callback, mav.send_callback_args, mav.send_callback_kwargs)
            mav.set_send_callback(self._on_sent)

    def _on_received(self, conn, msg) -> None:
        if msg.get_type() == "BAD_DATA":
            return
        self.writer.write_frame(msg.get_msgbuf(), link=LINK_RECEIVED)
        self.received += 1

    def _on_sent(self, msg, *args, **kwargs) -> None:
        if not self.writer.closed:
            self.writer.write_frame(msg.get_msgbuf(), link=LINK_SENT)
            self.sent += 1
        if self._previous_send is not None and self._previous_send[0] is not None:
            cb, a, kw = self._previous_send
            cb(msg, *(a or ()), **(kw or {}))

    def pump(self, duration_s: float) -> int:
        """Read (and so record) the connection's messages for duration_s wall seconds."""
        deadline = time.monotonic() + duration_s
        count = 0
        while (left := deadline - time.monotonic()) > 0:
            if self.conn.recv_match(blocking=True, timeout=min(left, 0.25)) is not None:
                count += 1
        return count

    def close(self) -> None:
        hooks = self.conn.message_hooks
        if self._on_received in hooks:
            hooks.remove(self._on_received)
        if self._previous_send is not None:
            cb, a, kw = self._previous_send
            self.conn.mav.send_callback, self.conn.mav.send_callback_args = cb, a
            self.conn.mav.send_callback_kwargs = kw
            self._previous_send = None
        self.writer.close()

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# What the figures and the summary need (log_series), in simulated Hz: the autopilot
# paces its streams on link time, which follows simulated time in a fast lockstep run.
RECORDING_RATES_HZ: dict[str, float] = {
    "LOCAL_POSITION_NED": 50.0,
    "ATTITUDE": 50.0,
    "POSITION_TARGET_LOCAL_NED": 50.0,
    "ATTITUDE_TARGET": 50.0,
    "AFTC_FAULT_STATUS": 50.0,
    "AFTC_CONTROL": 50.0,
    "SERVO_OUTPUT_RAW": 10.0,
}


class StreamError(RuntimeError):
    """The vehicle refused (or did not answer) a SET_MESSAGE_INTERVAL."""


def stream_for_recording(conn, sysid: int, rates: Mapping[str, float] | None = None, *,
                         compid: int = 1, timeout_s: float = 3.0, strict: bool = True) -> dict[str, int | None]:
    """SET_MESSAGE_INTERVAL for each message of `rates` (name -> Hz; default RECORDING_RATES_HZ;
    0 or less disables) to (sysid, compid); returns name -> MAV_RESULT (None: no answer).

    One command at a time: a COMMAND_ACK does not say which message it answers. Resent
    each second with confirmation + 1, as a GCS does, within timeout_s per message.
    strict: raise StreamError unless every one is ACCEPTED. Other messages read while
    waiting are consumed (a Recorder still records them).
    """
    from firmware_py.mavlink.dialect import aftc

    rates = RECORDING_RATES_HZ if rates is None else rates
    ids = {cls.msgname: msg_id for msg_id, cls in aftc.mavlink_map.items()}
    results: dict[str, int | None] = {}
    for name, hz in rates.items():
        if name not in ids:
            raise ValueError(f"unknown message {name!r}")
        if not math.isfinite(hz):
            raise ValueError(f"{name}: rate must be finite, got {hz!r}")
        interval = 1e6 / hz if hz > 0 else -1.0
        results[name] = _command_acked(conn, sysid, compid, aftc.MAV_CMD_SET_MESSAGE_INTERVAL,
                                       (float(ids[name]), interval), timeout_s, aftc)
    failed = {n: r for n, r in results.items() if r != aftc.MAV_RESULT_ACCEPTED}
    if strict and failed:
        raise StreamError("SET_MESSAGE_INTERVAL not accepted: " + ", ".join(
            f"{n} ({'no answer' if r is None else aftc.enums['MAV_RESULT'][r].name})"
            for n, r in failed.items()))
    return results


def _command_acked(conn, sysid, compid, command, params, timeout_s, aftc) -> int | None:
    p = list(params) + [0.0] * (7 - len(params))
    deadline = time.monotonic() + timeout_s
    confirmation = 0
    while (left := deadline - time.monotonic()) > 0:
        conn.mav.command_long_send(sysid, compid, command, confirmation, *p)
        resend = time.monotonic() + min(1.0, left)
        while (wait := resend - time.monotonic()) > 0:
            ack = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=wait)
            if (ack is not None and ack.command == command and ack.get_srcSystem() == sysid
                    and ack.get_srcComponent() == compid and ack.result != aftc.MAV_RESULT_IN_PROGRESS):
                return ack.result
        confirmation = min(confirmation + 1, 255)
    return None
