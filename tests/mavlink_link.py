"""A test link between two MAVLink endpoints: every message really packed and parsed."""
from __future__ import annotations

import random

from pymavlink.dialects.v20 import common as mavlink2


class Link:
    """One direction: pack with the sender's MAVLink, parse with the receiver's,
    optionally dropping a fraction of the messages (seeded)."""

    def __init__(self, src: tuple[int, int], loss: float = 0.0, seed: int = 0) -> None:
        self.tx = mavlink2.MAVLink(None, srcSystem=src[0], srcComponent=src[1])
        self.rx = mavlink2.MAVLink(None)
        self.loss, self.rng = loss, random.Random(seed)
        self.dropped = 0

    def carry(self, msgs: list) -> list:
        out = []
        for msg in msgs:
            decoded = self.rx.parse_buffer(msg.pack(self.tx)) or []
            assert len(decoded) == 1 and decoded[0].get_type() == msg.get_type()
            if self.loss and self.rng.random() < self.loss:
                self.dropped += 1
            else:
                out.append(decoded[0])
        return out
