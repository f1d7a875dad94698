"""The elevator actuator: deflection and rate limits (``elevator_limit_deg``,
``elevator_rate_limit_deg_s``; 0 switches a limit off).

The plant flies ``apply(u_cmd_k, u_applied_{k-1})`` over period k: the command
moved at most ``rate * h`` from the last applied value, then clipped to the
deflection limit. One implementation for the plant node and the offline loop,
so that both fly the same elevator. Batched: ``u`` is (N,).
"""
from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np


class ElevatorLimits:
    """Deflection limit ``limit_rad`` and per-step rate limit ``step_rad`` (0: off)."""

    def __init__(self, limit_rad: float, step_rad: float):
        self.limit = float(limit_rad)
        self.step = float(step_rad)

    @classmethod
    def from_params(cls, p: Mapping[str, Any], h_ns: int) -> "ElevatorLimits":
        return cls(math.radians(p["elevator_limit_deg"]),
                   math.radians(p["elevator_rate_limit_deg_s"]) * h_ns * 1e-9)

    @property
    def active(self) -> bool:
        return self.limit > 0.0 or self.step > 0.0

    def apply(self, u: np.ndarray, u_prev: np.ndarray) -> np.ndarray:
        """The elevator flown for the command ``u`` after ``u_prev`` was flown."""
        v = u
        if self.step > 0.0:
            v = np.clip(v, u_prev - self.step, u_prev + self.step)
        if self.limit > 0.0:
            v = np.clip(v, -self.limit, self.limit)
        return v
