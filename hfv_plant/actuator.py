"""The elevator actuator: a transport delay, a second-order servo, and the deflection and rate
limits (``elevator_delay_steps``, ``elevator_bandwidth_rad_s``, ``elevator_damping``,
``elevator_limit_deg``, ``elevator_rate_limit_deg_s``; every part off by default).

Over period k the plant flies :meth:`Actuator.step` of the command ``u_k``: the command of
``delay`` periods ago (0 before there is one) drives the servo ``delta'' = w^2 (c - delta) -
2 zeta w delta'`` (discretised exactly over the period, the command held: :func:`servo_map`),
the elevator flown is the servo's position at the period's end, moved at most ``rate * h``
from the last flown value and clipped to the deflection limit. With the servo off (bandwidth
0) the command passes straight to the limits. One implementation
(:func:`hfv_kernels.step.actuator_step`) for the plant node, the offline flights and the
laws' model of the actuator.
"""
from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np

from hfv_kernels import K as kernels, rows


def servo_map(bandwidth_rad_s: float, damping: float, h: float) -> tuple[np.ndarray, np.ndarray]:
    """The servo's exact map over one period ``h``, its command held (zero-order hold):
    ``[delta, delta']_{k+1} = Ad [delta, delta']_k + Bd c_k`` (``Ad`` 2x2, ``Bd`` (2,)) for
    ``delta'' = w^2 (c - delta) - 2 zeta w delta'``, from the matrix exponential of the servo
    augmented with the held command. The one discretisation of the servo: the plant's and the
    laws' :class:`Actuator` step with it, and hfv-analyze samples its loops with it
    (:mod:`hfv_control.sim.analysis`)."""
    w, z = bandwidth_rad_s, damping
    m = np.zeros((3, 3))
    m[0, 1], m[1, 0], m[1, 1], m[1, 2] = 1.0, -w * w, -2.0 * z * w, w * w
    from scipy.linalg import expm  # here: importing scipy costs a node half a second at start-up
    e = expm(m * h)
    return e[:2, :2], e[:2, 2]


class Actuator:
    """Limits ``limit_rad`` (|u|) and ``step_rad`` (per period), a delay of ``delay_steps``
    periods and a servo of ``bandwidth_rad_s`` (0: none) and ``damping`` over a period ``h``."""

    def __init__(self, limit_rad: float, step_rad: float, delay_steps: int = 0, bandwidth_rad_s: float = 0.0,
                 damping: float = 0.7, h: float = 1e-3, rate_rad_s: float = 0.0):
        self.limit, self.step_rad, self.delay = float(limit_rad), float(step_rad), int(delay_steps)
        self.bandwidth, self.damping, self.h = float(bandwidth_rad_s), float(damping), float(h)
        ad, bd = servo_map(self.bandwidth, self.damping, h) if self.bandwidth > 0.0 else (np.eye(2), np.zeros(2))
        self.cfg = kernels.as_cfg([self.limit, self.step_rad, self.delay, 1.0 if self.bandwidth > 0.0 else 0.0,
                                   *ad.ravel(), *bd, float(rate_rad_s)])
        self.reset()

    @classmethod
    def from_params(cls, p: Mapping[str, Any], h_ns: int, prefix: str = "") -> "Actuator":
        """The actuator the parameters describe (``prefix`` ``model.``: the one the laws assume)."""
        h = h_ns * 1e-9
        rate = math.radians(p[f"{prefix}elevator_rate_limit_deg_s"])
        return cls(math.radians(p[f"{prefix}elevator_limit_deg"]), rate * h, p[f"{prefix}elevator_delay_steps"],
                   p[f"{prefix}elevator_bandwidth_rad_s"], p[f"{prefix}elevator_damping"], h, rate)

    @property
    def active(self) -> bool:
        return self.limit > 0.0 or self.step_rad > 0.0 or self.delay > 0 or self.bandwidth > 0.0

    @property
    def step(self) -> float:
        """The rate limit per period (rad)."""
        return self.step_rad

    def reset(self, n: int = 1, at: float = 0.0) -> None:
        """At rest at ``at`` (the delay line full of it), for ``n`` runs."""
        self.state = np.zeros((n, kernels.actuator_state_size(self.cfg)))
        self.state[:, kernels.S_PREV] = self.state[:, kernels.S_POS] = at
        self.state[:, kernels.S_FIFO:] = at

    def takes_over(self, old: "Actuator | None") -> "Actuator":
        """This actuator (a retune's) carrying on from ``old``'s delay line and servo when their
        shapes allow: a retune must not restart the servo from rest, nor drop the commands in
        flight. Returns itself."""
        if old is not None and old.state.shape == self.state.shape:
            self.state = old.state
        return self

    def fly(self, u: np.ndarray) -> np.ndarray:
        """The elevator flown over this period for the commands ``u`` (N,): one step of the
        whole actuator (its state advances)."""
        u = np.ascontiguousarray(u, dtype=float).reshape(-1)
        if not self.active:
            return u
        out = np.empty_like(u)
        kernels.actuator_step_batch(self.cfg, self.state, u, out)
        return out

    def apply(self, u: np.ndarray, u_prev: np.ndarray) -> np.ndarray:
        """The limits alone: the elevator flown for ``u`` after ``u_prev`` was flown (no state)."""
        if self.limit <= 0.0 and self.step_rad <= 0.0:
            return u
        u = np.ascontiguousarray(u, dtype=float).reshape(-1)
        out = np.empty_like(u)
        kernels.actuator_batch(self.cfg, u, rows(u_prev, u.shape), out)
        return out

