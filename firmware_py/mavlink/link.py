"""One MAVLink endpoint of the autopilot (a GCS link or the HIL link), without I/O.

A `Link` turns datagrams into messages and messages into datagrams for its peers:
its own pymavlink codec (sequence numbers and signing are per link), the peers it
sends to (the configured one plus whoever talked to it lately, as PX4 answers the
address a GCS writes from), and counters of what it had to drop.

Signing (MAVLink 2, mavlink.io "Message Signing"): with a key, outgoing frames are
signed and incoming frames must pass `check_signed_frame`: the signature first, then
the stream's timestamp, and only a frame that passed both advances the stream's and
the link's timestamps (pymavlink's own check records the timestamp before it compares
the signature, so a frame forged with a future timestamp would lock the genuine
sender out). Unsigned frames are refused except RADIO_STATUS (the spec's exception for
telemetry radios); every refusal is counted by reason. Frames relayed from another
component (the plant) are re-signed with this link's key, since the GCS checks them too.
"""
from __future__ import annotations

import hashlib
import hmac
import struct
import types
from dataclasses import dataclass, field

from pymavlink.generator.mavcrc import x25crc

from firmware_py.mavlink.dialect import aftc

Addr = tuple[str, int]
PEER_TTL_S = 30.0
MAX_PEERS = 8
SIGNING_EPOCH = 1420070400          # 2015-01-01 UTC, MAVLink signing's time origin
IFLAG_SIGNED = aftc.MAVLINK_IFLAG_SIGNED
NEW_STREAM_BEHIND_MAX = 6_000_000   # 10 us units: a new stream may start up to 1 min behind us
MAX_STREAMS = 64                    # remembered (link id, sysid, compid) streams per link
ACCEPTED_UNSIGNED = frozenset({aftc.MAVLINK_MSG_ID_RADIO_STATUS})


def signing_key(text: str) -> bytes:
    """A 32-byte key from 64 hex digits, or the SHA-256 of a passphrase (as MAVProxy does)."""
    text = text.strip()
    if not text:
        raise ValueError("signing key is empty")
    try:
        raw = bytes.fromhex(text)
        if len(raw) == 32:
            return raw
    except ValueError:
        pass
    return hashlib.sha256(text.encode()).digest()


def signing_timestamp(unix_s: float) -> int:
    """MAVLink signing timestamp: 10 us units since 2015-01-01."""
    return max(0, int((unix_s - SIGNING_EPOCH) * 100_000))


def check_signed_frame(signing, msgbuf: bytes, src_system: int, src_component: int) -> str | None:
    """Why the signed MAVLink 2 frame `msgbuf` is refused, or None if it is accepted.

    The order is the spec's and the C library's: the 48-bit signature over the whole
    frame (header to timestamp) first, then the timestamp against the stream's last one
    (a stream is (link id, sysid, compid)); a new stream may start at most one minute
    behind our timestamp. Only an accepted frame updates the stream's timestamp and
    raises ours to it (`signing` is a pymavlink MAVLinkSigning)."""
    frame = bytes(msgbuf)
    expected = hashlib.sha256(signing.secret_key + frame[:-6]).digest()[:6]
    if not hmac.compare_digest(expected, frame[-6:]):
        return "bad signature"
    link_id = frame[-13]
    timestamp = int.from_bytes(frame[-12:-6], "little")
    streams = signing.stream_timestamps
    key = (link_id, src_system, src_component)
    last = streams.get(key)
    if last is not None and timestamp <= last:
        return "old timestamp"
    if last is None and timestamp + NEW_STREAM_BEHIND_MAX < signing.timestamp:
        return "new stream over 1 min behind"
    if last is None and len(streams) >= MAX_STREAMS:       # forget the stalest stream
        del streams[min(streams, key=streams.get)]
    streams[key] = timestamp
    signing.timestamp = max(signing.timestamp, timestamp)
    return None


def enforce_signing_rules(mav) -> None:
    """Have the pymavlink codec `mav` check signed frames with `check_signed_frame`.

    The reason of the last refusal is left in `mav.signature_refusal` for the
    codec's allow_unsigned_callback, which pymavlink calls for each refused frame."""
    def check_signature(self, msgbuf, src_system, src_component) -> bool:
        self.signature_refusal = check_signed_frame(self.signing, msgbuf, src_system, src_component)
        return self.signature_refusal is None
    mav.signature_refusal = None
    mav.check_signature = types.MethodType(check_signature, mav)


@dataclass
class LinkStats:
    received: int = 0
    sent: int = 0
    bad_frames: int = 0           # CRC, truncation, garbage
    bad_signature: int = 0        # refused by the signing rules (reasons in `refused`)
    accepted_unsigned: int = 0    # unsigned frames let through while signing (RADIO_STATUS)
    refused: dict = field(default_factory=dict)
    unknown_ids: int = 0
    not_for_us: int = 0
    send_errors: int = 0
    reasons: dict = field(default_factory=dict)


class Link:
    def __init__(self, name: str, sysid: int, compid: int, link_id: int, default_peer: Addr | None):
        self.name = name
        self.link_id = link_id
        self.default_peer = default_peer
        self.mav = aftc.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.mav.robust_parsing = True
        enforce_signing_rules(self.mav)
        self.peers: dict[Addr, float] = {}
        self.stats = LinkStats()

    # ---- signing -------------------------------------------------------------
    @property
    def signing(self) -> bool:
        return self.mav.signing.secret_key is not None

    def set_key(self, key: bytes | None, timestamp: int) -> None:
        s = self.mav.signing
        if key is None or not any(key):
            s.secret_key, s.sign_outgoing = None, False
            return
        s.secret_key, s.sign_outgoing, s.link_id = bytes(key), True, self.link_id
        s.timestamp = max(s.timestamp, timestamp)
        s.allow_unsigned_callback = self._unverified

    @property
    def signing_timestamp(self) -> int:
        """The timestamp the next signed frame gets (0 when not signing): the shell stores it."""
        return self.mav.signing.timestamp if self.signing else 0

    def _unverified(self, mav, msg_id: int) -> bool:
        """pymavlink's hook for a frame that is unsigned or failed check_signed_frame."""
        reason, mav.signature_refusal = mav.signature_refusal or "unsigned", None
        if reason == "unsigned" and msg_id in ACCEPTED_UNSIGNED:
            self.stats.accepted_unsigned += 1
            return True
        self.stats.refused[reason] = self.stats.refused.get(reason, 0) + 1
        return False

    # ---- in ------------------------------------------------------------------
    def receive(self, data: bytes, addr: Addr, now: float) -> list:
        """Decoded messages of one datagram (bad frames counted, never raised)."""
        try:
            msgs = self.mav.parse_buffer(data) or []
        except Exception as err:                    # pymavlink raises on some garbage
            self._bad(f"parser: {type(err).__name__}")
            msgs = []
        if self.mav.buf_len() > 0:
            # A datagram holds whole frames: a partial one is garbage, not the start of the
            # next datagram's frame (kept, it would spoil a good frame from anyone after it).
            self._bad("truncated frame")
        self._reset_parser()
        if not msgs:
            return []
        good = []
        for m in msgs:
            kind = m.get_type()
            if kind == "BAD_DATA":
                reason = getattr(m, "reason", "")
                if "signature" in reason:
                    self.stats.bad_signature += 1
                else:
                    self._bad(reason.split(" in msgID")[0][:40])
            elif kind == "UNKNOWN" or kind.startswith("UNKNOWN_"):
                self.stats.unknown_ids += 1
            else:
                good.append(m)
        if good:
            self.stats.received += len(good)
            if not self.signing or any(m.get_signed() for m in good):
                self._learn(addr, now)        # never answer whoever sent only unsigned frames
        return good

    def _reset_parser(self) -> None:
        self.mav.buf, self.mav.buf_index = bytearray(), 0
        self.mav.expected_length = aftc.HEADER_LEN_V1 + 2

    def _bad(self, reason: str) -> None:
        self.stats.bad_frames += 1
        self.stats.reasons[reason] = self.stats.reasons.get(reason, 0) + 1

    def _learn(self, addr: Addr, now: float) -> None:
        if addr == self.default_peer:
            return
        self.peers[addr] = now
        if len(self.peers) > MAX_PEERS:
            del self.peers[min(self.peers, key=self.peers.get)]

    def destinations(self, now: float) -> list[Addr]:
        for a in [a for a, seen in self.peers.items() if now - seen > PEER_TTL_S]:
            del self.peers[a]
        out = list(self.peers)
        if self.default_peer is not None:
            out.append(self.default_peer)
        return out

    # ---- out -----------------------------------------------------------------
    def pack(self, msg) -> bytes:
        frame = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256        # pack() alone does not advance it
        return frame

    def relay(self, frame: bytes) -> bytes:
        """A MAVLink 2 frame from another component, re-signed if this link signs."""
        if not self.signing or len(frame) < 12 or frame[0] != 0xFD:
            return frame
        if frame[2] & IFLAG_SIGNED:                  # strip a foreign signature
            frame = frame[:-13]
        entry = aftc.mavlink_map.get(frame[7] | frame[8] << 8 | frame[9] << 16)
        if entry is None:
            return frame
        buf = bytearray(frame[:-2])
        buf[2] |= IFLAG_SIGNED
        crc = x25crc(buf[1:])
        crc.accumulate(struct.pack("B", entry.crc_extra))
        buf += struct.pack("<H", crc.crc)
        s = self.mav.signing
        buf += struct.pack("<BQ", s.link_id, s.timestamp)[:7]
        buf += hashlib.sha256(s.secret_key + bytes(buf)).digest()[:6]
        s.timestamp += 1
        return bytes(buf)
