"""Declared parameter table, its JSON persistence, and the PARAM_* protocol.

Value encoding on the wire is C-cast (advertise MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST,
see ``CAPABILITIES``): an INT32 parameter travels as the float equal to its value. To
keep that exact, INT32 bounds are limited to +-2**24 (float32 has a 24-bit mantissa).
Float parameters are stored rounded to float32, what the wire carries, so the value
echoed to a GCS is the value stored and a GCS sending back a float32-rounded max
(0.1 -> 0.100000001) is not refused.

Protocol choices (the spec leaves them open):
- PARAM_SET of an unknown name: no PARAM_VALUE (there is no value to echo), one
  STATUSTEXT WARNING naming it; the GCS times out as the spec expects.
- PARAM_REQUEST_READ: param_index >= 0 selects by index, any negative (-1 by the spec)
  by name; an unknown name / index gets silence (GCSes probe names).
- PARAM_SET refused (NaN, inf, out of range, not an integer for INT32): PARAM_VALUE
  with the old value, then a STATUSTEXT WARNING with the reason.
- PARAM_SET's param_type is ignored: the declared type rules (C-cast makes the
  number meaningful either way).
- PARAM_REQUEST_LIST is best effort: PARAM_VALUEs are paced (``burst`` per
  ``slice_s``); a second request re-queues what was already sent, after what is
  still pending, so repeated requests cannot starve the tail of the table.
"""
from __future__ import annotations

import json
import math
import os
import struct
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from pymavlink.dialects.v20 import common as mavlink2

from firmware_py.files import write_atomic

from .wire import Message, addressed_to, statustext, text

ParamType = Literal["float", "int32"]
Value = float | int

NAME_LEN = 16                     # PARAM_VALUE.param_id is char[16]
INT_EXACT = 2 ** 24               # largest int32 magnitude exact as float32
FILE_VERSION = 1
CAPABILITIES = mavlink2.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
WIRE_TYPE = {"float": mavlink2.MAV_PARAM_TYPE_REAL32, "int32": mavlink2.MAV_PARAM_TYPE_INT32}


def _f32(x: float) -> float:
    """x rounded to float32 (OverflowError beyond float32 range)."""
    return struct.unpack("<f", struct.pack("<f", x))[0]


@dataclass(frozen=True)
class ParamDef:
    """One declared parameter. Checked at declaration so a bad table fails at import."""
    name: str
    type: ParamType
    default: Value
    min: Value
    max: Value
    unit: str = ""
    description: str = ""

    def __post_init__(self) -> None:
        if not (1 <= len(self.name) <= NAME_LEN and self.name.isascii() and self.name.isprintable()):
            raise ValueError(f"param name {self.name!r}: 1..{NAME_LEN} printable ASCII chars")
        if self.type not in WIRE_TYPE:
            raise ValueError(f"{self.name}: type must be 'float' or 'int32', not {self.type!r}")
        for label in ("default", "min", "max"):
            v = getattr(self, label)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"{self.name}: {label} must be a finite number")
            if self.type == "int32" and (not float(v).is_integer() or abs(v) > INT_EXACT):
                raise ValueError(f"{self.name}: int32 {label} must be an integer within +-2**24")
            if self.type == "float" and abs(v) > 3.4e38:
                raise ValueError(f"{self.name}: {label} beyond float32 range")
        if not self.min <= self.default <= self.max:
            raise ValueError(f"{self.name}: default outside [min, max]")

    def coerce(self, value: object) -> Value:
        """The value as stored (float32-rounded float or int), or ValueError(reason)."""
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError("not a number")
        if math.isnan(value):
            raise ValueError("NaN")
        if math.isinf(value):
            raise ValueError("infinite")
        if self.type == "int32":
            if not float(value).is_integer():
                raise ValueError("not an integer")
            stored: Value = int(value)
            lo, hi = self.min, self.max
        else:
            try:
                stored = _f32(float(value))
            except OverflowError:
                raise ValueError("beyond float32 range") from None
            lo, hi = _f32(self.min), _f32(self.max)
        if not lo <= stored <= hi:
            raise ValueError(f"out of range [{self.min:g}, {self.max:g}]")
        return stored


class ParamTable:
    """Current values of a fixed, ordered set of declared parameters."""

    def __init__(self, defs: Iterable[ParamDef]) -> None:
        self._defs = tuple(defs)
        self._index = {d.name: i for i, d in enumerate(self._defs)}
        if len(self._index) != len(self._defs):
            raise ValueError("duplicate parameter names")
        self._values: list[Value] = [d.coerce(d.default) for d in self._defs]

    def __len__(self) -> int:
        return len(self._defs)

    def __contains__(self, name: object) -> bool:
        return name in self._index

    def __getitem__(self, name: str) -> Value:
        return self._values[self._index[name]]

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(d.name for d in self._defs)

    def index(self, name: str) -> int:
        return self._index[name]

    def definition(self, key: str | int) -> ParamDef:
        return self._defs[key if isinstance(key, int) else self._index[key]]

    def value_at(self, index: int) -> Value:
        return self._values[index]

    def set(self, name: str, value: object) -> str | None:
        """Store value; None if accepted, else the reason it was refused (value kept)."""
        i = self._index.get(name)
        if i is None:
            return "unknown parameter"
        try:
            self._values[i] = self._defs[i].coerce(value)
        except ValueError as refused:
            return str(refused)
        return None

    def values(self) -> dict[str, Value]:
        return {d.name: v for d, v in zip(self._defs, self._values)}

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write atomically: a crash leaves either the old file or the new one."""
        data = {"version": FILE_VERSION, "params": self.values()}
        write_atomic(path, json.dumps(data, indent=1, allow_nan=False) + "\n")

    def load(self, path: str | os.PathLike[str]) -> list[str]:
        """Apply the valid entries of a saved file; return warnings for the rest.

        A missing file is a first start (no warning). An unreadable or malformed
        file, unknown names and invalid values are skipped with a warning each,
        leaving those parameters at their current values.
        """
        path = Path(path)
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            return []
        except (OSError, UnicodeDecodeError, ValueError) as e:
            return [f"{path}: unreadable ({e.__class__.__name__}), parameters left at defaults"]
        params = data.get("params") if isinstance(data, dict) else None
        if not isinstance(params, dict) or data.get("version") != FILE_VERSION:
            return [f"{path}: not a version {FILE_VERSION} parameter file, parameters left at defaults"]
        warnings = []
        for name, value in params.items():
            if name not in self._index:
                warnings.append(f"{path}: unknown parameter {name!r} ignored")
            elif (reason := self.set(name, value)) is not None:
                warnings.append(f"{path}: {name} = {value!r} ignored ({reason})")
        return warnings


@dataclass(frozen=True)
class ParamChanged:
    """A PARAM_SET changed a value (the shell persists, the autopilot re-reads)."""
    name: str
    value: Value


class ParamProtocol:
    """Vehicle side of the MAVLink parameter protocol over a ParamTable (sans-I/O)."""

    def __init__(self, table: ParamTable, sysid: int, compid: int, *,
                 burst: int = 10, slice_s: float = 0.05) -> None:
        if burst < 1 or slice_s < 0:
            raise ValueError("burst >= 1 and slice_s >= 0 required")
        self.table = table
        self.sysid, self.compid = sysid, compid
        self.burst, self.slice_s = burst, slice_s
        self._urgent: list[Message] = []        # replies to READ / SET: never paced
        self._stream: dict[int, None] = {}      # indices still to send for REQUEST_LIST (ordered set)
        self._slice_end = -math.inf
        self._budget = 0
        self._events: list[ParamChanged] = []
        self._now = -math.inf                   # last time seen, for "due now" timers

    def receive(self, msg: Message, now: float) -> None:
        self._now = now
        if not addressed_to(msg, self.sysid, self.compid):
            return
        kind = msg.get_type()
        if kind == "PARAM_REQUEST_LIST":
            # keep the pending order, then re-queue the rest
            self._stream.update(dict.fromkeys(range(len(self.table))))
        elif kind == "PARAM_REQUEST_READ":
            self._on_read(msg)
        elif kind == "PARAM_SET":
            self._on_set(msg)

    def messages_to_send(self, now: float) -> list[Message]:
        self._now = now
        out, self._urgent = self._urgent, []
        if self._stream:
            if now >= self._slice_end:
                self._slice_end, self._budget = now + self.slice_s, self.burst
            for _ in range(min(self._budget, len(self._stream))):
                index = next(iter(self._stream))
                del self._stream[index]
                out.append(self.value_message(index))
                self._budget -= 1
        return out

    def get_timer(self) -> float | None:
        """When messages_to_send will next yield streamed values (None: nothing pending)."""
        if self._urgent:
            return self._now
        if not self._stream:
            return None
        return self._slice_end if self._budget == 0 else self._now

    def handle_timer(self, now: float) -> None:
        """Nothing to do: pacing is applied in messages_to_send."""

    def next_event(self) -> ParamChanged | None:
        return self._events.pop(0) if self._events else None

    @property
    def streaming(self) -> bool:
        return bool(self._stream)

    def value_message(self, index: int) -> Message:
        d = self.table.definition(index)
        return mavlink2.MAVLink_param_value_message(
            d.name.encode("ascii"), float(self.table.value_at(index)), WIRE_TYPE[d.type],
            len(self.table), index)

    def _on_read(self, msg: Message) -> None:
        if msg.param_index >= 0:
            index = msg.param_index if msg.param_index < len(self.table) else None
        else:
            name = text(msg.param_id)
            index = self.table.index(name) if name in self.table else None
        if index is not None:
            self._urgent.append(self.value_message(index))

    def _on_set(self, msg: Message) -> None:
        name = text(msg.param_id)
        if name not in self.table:
            self._urgent.extend(statustext(f"PARAM_SET: unknown parameter {name}"))
            return
        old = self.table[name]
        reason = self.table.set(name, msg.param_value)
        self._urgent.append(self.value_message(self.table.index(name)))
        if reason is not None:
            self._urgent.extend(statustext(f"{name} refused: {reason}"))
        elif self.table[name] != old:
            self._events.append(ParamChanged(name, self.table[name]))
