"""What every law shares: the table of laws, the command vector, and step 2's common state."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from hfv_plant.plant import period_ns

from hfv_kernels import K, rows
from hfv_control.core.adaptive import MRAC


@dataclass(frozen=True)
class LawSpec:
    inversion: str
    adaptive: bool
    observer: bool


LAWS: dict[str, LawSpec] = {
    "nominal": LawSpec("cascade", False, False),
    "adaptive": LawSpec("cascade", True, False),
    "hybrid": LawSpec("cascade", True, True),
    "paper_literal": LawSpec("paper_literal", True, True),
    "indi": LawSpec("indi", False, False),
    "indi_observer": LawSpec("indi", False, True),
}


def reference_from_params(p: Mapping[str, Any]) -> np.ndarray:
    """``r = [alpha_c, q_c, theta_c]`` in rad, rad/s, rad."""
    return np.radians([p["alpha_c_deg"], p["q_c_deg_s"], p["theta_c_deg"]])


class ControllerBase:
    """What step 2 of every law shares (batched over N runs): the law's spec, the period, and
    ``delta``, the filtered backward difference of ``dhat`` (``dhat3_dot``, docs/design.md section 3)."""

    #: Only the incremental laws use the measured pitch acceleration.
    needs_qdot = False
    #: The adaptive laws' MRAC (None: no adaptation).
    mrac: MRAC | None = None

    def __init__(self, p: Mapping[str, Any]):
        self.spec = LAWS[p["law"]]
        self.h = period_ns(p["control_rate_hz"]) * 1e-9
        tau = p["cascade.dhat_dot_tau_steps"] * self.h
        self.gain = self.h / (tau + self.h)

    @property
    def uses_observer(self) -> bool:
        return self.spec.observer

    def reset(self, x0: np.ndarray) -> np.ndarray:
        """Zero the dhat filter (and the MRAC's state from ``x0``); returns ``x0`` as (N, 3)."""
        x0 = np.atleast_2d(np.asarray(x0, float))
        self.dhat_prev = np.zeros_like(x0)
        self.delta = np.zeros_like(x0)
        if self.mrac is not None:
            self.mrac.reset(x0)
        return x0

    def dhat_rate(self, dhat: np.ndarray) -> np.ndarray:
        """Advance the filtered ``dhat`` derivative with ``dhat_k`` (in place); returns ``delta_k``."""
        dhat = rows(dhat, self.delta.shape)
        K.dhat_rate_batch(self.gain, self.h, self.delta, self.dhat_prev, dhat)
        return self.delta

    def restart_dhat_rate(self, dhat: np.ndarray) -> None:
        """Take ``dhat`` as the current estimate with no derivative (an estimate that appears,
        vanishes or is taken over mid-flight must not kick the command)."""
        self.delta = np.zeros_like(self.delta)
        self.dhat_prev = np.array(np.broadcast_to(dhat, self.delta.shape), dtype=float)

    def hedge(self, u: np.ndarray, u_model: np.ndarray) -> None:
        """After :meth:`step` returned ``u``: the adaptive laws hedge their reference model with
        what the law's actuator model flies for it, ``u_model`` (docs/design.md section 3; nothing
        for the other laws, or with hedging off)."""
        if self.mrac is not None:
            self.mrac.hedge(u, u_model)

    def adaptation(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(Theta1, Theta2, xm)``; the neutral values for non-adaptive laws."""
        if self.mrac is None:
            n = self.delta.shape[0]
            return np.zeros((n, 3)), np.ones(n), np.full((n, 3), math.nan)
        return self.mrac.theta1, self.mrac.theta2, self.mrac.xm
