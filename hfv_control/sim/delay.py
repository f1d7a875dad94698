"""How much transport delay a law survives in the nonlinear simulation: the smallest
``elevator_delay_steps`` at which the flight stops settling, found by a vectorised bisection.

Each round flies one batch of ``width`` delays spread over the bracket still open (one
:func:`~hfv_control.sim.offline.simulate_batch` call, theta's metrics only) and keeps the
sub-bracket where settling stops, so ``n_max = 1000`` takes three or four rounds. Settling
need not be lost once and for all (an adapting law can settle again a few periods further:
paper_ideal's adaptive law settles at 20, 21 and 23 periods, not at 18, 19 or 22), so a last
batch flies every delay below the one found and the first that does not settle is returned. The laws
assume the scenario's own actuator (``model.actuator: custom`` with its values): the delay
swept is one the law does not know about, the one a delay margin measures.
"""
from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from hfv_kernels import K
from hfv_control.sim.offline import ACTUATOR_KEYS, simulate_batch


def assumed_nominal(p: Mapping[str, Any]) -> dict[str, Any]:
    """``p`` with the law's actuator model pinned to ``p``'s actuator (unchanged if already custom/none)."""
    if p["model.actuator"] != "plant":
        return dict(p)
    return {**p, "model.actuator": "custom", **{f"model.{k}": p[k] for k in ACTUATOR_KEYS}}


def settles(p: Mapping[str, Any], delays) -> np.ndarray:
    """Whether theta settles, for each of ``delays`` (one batch)."""
    base = assumed_nominal(p)
    batch = simulate_batch([{**base, "elevator_delay_steps": int(n)} for n in delays], record="theta")
    return batch.theta_results[:, K.R_SETTLED] == K.SETTLED


def first_unsettling_delay(p: Mapping[str, Any], n_max: int = 1000, width: int = 8) -> int | None:
    """The smallest ``elevator_delay_steps`` (>= the scenario's) at which ``p``'s flight does not
    settle; None if no delay the bisection flies up to ``n_max`` stops it. Raises ValueError if
    it does not settle at the scenario's own delay."""
    lo = first = int(p["elevator_delay_steps"])  # settles (checked below)
    hi = int(n_max)
    ok = settles(p, [lo, hi])
    if not ok[0]:
        raise ValueError(f"law {p['law']}: the flight does not settle even at the scenario's delay ({lo} periods)")
    if ok[1]:
        return None
    while hi - lo > 1:  # invariant: lo settles, hi does not
        probe = np.unique(np.linspace(lo, hi, width + 2).round().astype(int)[1:-1])
        probe = probe[(probe > lo) & (probe < hi)]
        if probe.size == 0:
            probe = np.arange(lo + 1, hi)
        ok = settles(p, probe)
        bad = np.flatnonzero(~ok)
        hi = int(probe[bad[0]]) if bad.size else hi
        good = probe[:bad[0]] if bad.size else probe
        lo = int(good[-1]) if good.size else lo
    below = np.arange(first + 1, hi)
    if below.size:
        ok = settles(p, below)
        if not ok.all():
            return int(below[np.flatnonzero(~ok)[0]])
    return hi
