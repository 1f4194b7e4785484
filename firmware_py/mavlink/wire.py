"""Small helpers shared by the protocol modules: addressing and text fields."""
from __future__ import annotations

import itertools
from typing import Protocol

from pymavlink.dialects.v20 import common as mavlink2

Message = mavlink2.MAVLink_message
Sender = tuple[int, int]          # (system id, component id) of a message's source

STATUSTEXT_LEN = 50               # STATUSTEXT.text is char[50]


class Endpoint(Protocol):
    """What the asyncio shell needs from every protocol object."""

    def receive(self, msg: Message, now: float) -> None: ...
    def messages_to_send(self, now: float) -> list[Message]: ...
    def get_timer(self) -> float | None: ...
    def handle_timer(self, now: float) -> None: ...


def sender_of(msg: Message) -> Sender:
    return (msg.get_srcSystem(), msg.get_srcComponent())


def addressed_to(msg: Message, sysid: int, compid: int) -> bool:
    """True if msg targets us or broadcasts (0) at both system and component level.

    Messages without target fields (e.g. broadcasts by design) count as ours.
    """
    system = getattr(msg, "target_system", 0)
    component = getattr(msg, "target_component", 0)
    return system in (0, sysid) and component in (0, compid)


def text(field: str | bytes) -> str:
    """A char[N] field as str: pymavlink decodes to str, but accept bytes too."""
    if isinstance(field, bytes):
        field = field.split(b"\x00", 1)[0].decode("ascii", errors="replace")
    return field.split("\x00", 1)[0]


_chunked_ids = itertools.count(1)


def statustext(message: str, severity: int = mavlink2.MAV_SEVERITY_WARNING) -> list[Message]:
    """STATUSTEXT(s) for message: one if it fits in 50 characters, else MAVLink 2 chunks
    (same id, chunk_seq 0, 1, ...; a shorter, null-padded last chunk ends it, an empty
    one if the text divides evenly), which MAVProxy and QGC put back together."""
    raw = message.encode("ascii", errors="replace")
    if len(raw) <= STATUSTEXT_LEN:
        return [mavlink2.MAVLink_statustext_message(severity, raw)]
    ident = next(_chunked_ids) % 65535 + 1
    chunks = [raw[i:i + STATUSTEXT_LEN] for i in range(0, len(raw), STATUSTEXT_LEN)]
    if len(chunks[-1]) == STATUSTEXT_LEN:
        chunks.append(b"")
    return [mavlink2.MAVLink_statustext_message(severity, c, ident, k) for k, c in enumerate(chunks)]
