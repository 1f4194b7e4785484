"""Physical motor faults, applied in the plant only.

A fault is `MOTOR:LOSS@T` (loss of effectiveness: thrust and drag torque of that
rotor scaled by 1 - LOSS from onset time T), with kind `loe` (default), `off`
(total loss, LOSS = 1) or `stuck` (the rotor keeps the speed it had at onset).
Several faults may be active at once; on one motor the latest onset wins.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np

from firmware_py.core.jit import kernel

FAULT_KINDS = ("loe", "off", "stuck")
_SPEC = re.compile(r"^\s*(\d+)\s*:\s*([^@]+?)\s*(?:@\s*(.+?))?\s*(?::(loe|off|stuck))?\s*$")


@dataclass(frozen=True)
class MotorFault:
    motor: int          # 1..4, the paper's numbering
    loss: float         # 0..1
    onset_s: float = 0.0
    kind: str = "loe"

    def __post_init__(self) -> None:
        if not isinstance(self.motor, int) or not 1 <= self.motor <= 4:
            raise ValueError(f"motor must be 1-4, got {self.motor!r}")
        if not (isinstance(self.loss, float | int) and math.isfinite(self.loss)) or not 0.0 <= self.loss <= 1.0:
            raise ValueError(f"loss must be a number in [0, 1], got {self.loss!r}")
        if not math.isfinite(self.onset_s) or self.onset_s < 0:
            raise ValueError(f"onset time must be a finite number >= 0, got {self.onset_s!r}")
        if self.kind not in FAULT_KINDS:
            raise ValueError(f"fault kind must be one of {FAULT_KINDS}, got {self.kind!r}")

    @property
    def effectiveness(self) -> float:
        return 0.0 if self.kind == "off" else 1.0 - (self.loss if self.kind == "loe" else 0.0)

    @classmethod
    def parse(cls, spec: str) -> "MotorFault":
        """`1:0.55@40`, `2:0.3`, `3:1@10:off`; loss may be given in % (`1:55%@40`)."""
        m = _SPEC.match(spec)
        if not m:
            raise ValueError(f"bad fault {spec!r}: expected MOTOR:LOSS@T, e.g. 1:0.55@40")
        motor_s, loss_s, at_s, kind = m.groups()
        try:
            loss = float(loss_s[:-1]) / 100.0 if loss_s.endswith("%") else float(loss_s)
            onset = float(at_s) if at_s is not None else 0.0
        except ValueError:
            raise ValueError(f"bad fault {spec!r}: loss and time must be numbers") from None
        kind = kind or "loe"
        if kind == "off":
            loss = 1.0
        return cls(int(motor_s), loss, onset, kind)

    def __str__(self) -> str:
        return f"{self.motor}:{self.loss:g}@{self.onset_s:g}" + ("" if self.kind == "loe" else f":{self.kind}")


class FaultSchedule:
    """Per-vehicle fault lists turned into the plant's EFF/STUCK arrays over time.

    The lists are held as arrays (vehicle, fault in onset order) so the batch simulator's
    compiled loop applies them with the same `apply_due` as this class."""

    def __init__(self, faults_per_vehicle: list[list[MotorFault]]):
        self.faults = [sorted(fs, key=lambda f: f.onset_s) for fs in faults_per_vehicle]
        n = len(self.faults)
        mf = max([1] + [len(fs) for fs in self.faults])
        self.onset = np.full((n, mf), np.inf)
        self.motor = np.zeros((n, mf), dtype=np.int64)        # 0-based
        self.is_stuck = np.zeros((n, mf), dtype=np.bool_)
        self.effectiveness = np.ones((n, mf))
        for i, fs in enumerate(self.faults):
            for j, f in enumerate(fs):
                self.onset[i, j], self.motor[i, j] = f.onset_s, f.motor - 1
                self.is_stuck[i, j], self.effectiveness[i, j] = f.kind == "stuck", f.effectiveness
        self.count = np.array([len(fs) for fs in self.faults], dtype=np.int64)
        self.next = np.zeros(n, dtype=np.int64)
        self.eff = np.ones((n, 4))
        self.stuck = np.zeros((n, 4), dtype=np.bool_)
        self.stuck_w = np.zeros((n, 4))

    @property
    def arrays(self) -> tuple:
        """What `apply_due` takes after (i, t, W)."""
        return (self.onset, self.motor, self.is_stuck, self.effectiveness, self.count, self.next,
                self.eff, self.stuck, self.stuck_w)

    def apply(self, t: float, W: np.ndarray) -> bool:
        """Activate faults whose onset has come (t in s). Returns True if anything changed."""
        changed = False
        for i in range(len(self.faults)):
            changed |= apply_due(i, float(t), W, *self.arrays)
        return changed


@kernel
def apply_due(i, t, W, onset, motor, is_stuck, effectiveness, count, nxt, eff, stuck, stuck_w):
    """Vehicle i's faults due at t (1 ns tolerance): a stuck rotor keeps its speed W now."""
    changed = False
    while nxt[i] < count[i] and onset[i, nxt[i]] <= t + 1e-9:
        k = nxt[i]
        j = motor[i, k]
        if is_stuck[i, k]:
            stuck[i, j] = True
            stuck_w[i, j] = W[i, j]
            eff[i, j] = 1.0
        else:
            stuck[i, j] = False
            eff[i, j] = effectiveness[i, k]
        nxt[i] += 1
        changed = True
    return changed
