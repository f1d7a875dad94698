"""Tracking metrics of a flight (the truth's theta, alpha, q and mu against their commands).

Per channel, with ``e = y - r`` and ``step = r - y(0)``:

- ``ts``: the first time after which ``|e| <= band% * |step|`` for the rest of
  the run. A channel is *settled* only if it is within the band over the whole
  steady-state window (the last ``window`` seconds, where ``ess`` is taken, so a
  settled channel has ``ess`` within the band); one outside the band anywhere in
  that window, at the end or passing through (a limit cycle), is *not settled*
  (``settled=False``, ``ts=None``), never a number;
- ``ess``: ``max |e|`` over the last ``window`` seconds;
- ``ov``: overshoot beyond the command, in % of the step (0 if none).

A channel with no step (``r == y(0)``, a regulation channel) has no settling
time or overshoot: ``settled``, ``ts`` and ``ov`` are ``None``.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Iterable, Mapping

import math

import numpy as np

from hfv_kernels import K as kernels

#: A channel whose error over the ess window exceeds this (rad; rad/s for q), or that became
#: non-finite, has departed: every table's time-to-settle cell reads "diverged" (docs/design.md,
#: metrics), and a campaign counts the run apart.
DIVERGED_RAD = 1.0


def diverged(ess) -> bool:
    """``ess`` (None: the channel became non-finite) says the channel departed."""
    return ess is None or ess > DIVERGED_RAD


@dataclass(frozen=True)
class ChannelMetrics:
    settled: bool | None
    ts_s: float | None
    ess: float | None
    ov_pct: float | None
    step: float

    def as_dict(self) -> dict:
        return asdict(self)


def channel_metrics(t: np.ndarray, y: np.ndarray, r: float, *, band_pct: float = 2.0,
                    window_s: float = 2.0) -> ChannelMetrics:
    """Metrics of one channel ``y(t)`` tracking the constant command ``r`` (the compiled
    :func:`hfv_kernels.step.track_series`; the campaigns stream the same functions)."""
    out = np.empty(5)
    kernels.track_series(np.ascontiguousarray(t, dtype=float), np.ascontiguousarray(y, dtype=float), float(r),
                         float(band_pct), float(window_s), np.empty(int(kernels.T_SIZE)), out)
    return from_kernel(out)


def from_kernel(out: np.ndarray) -> ChannelMetrics:
    """A :class:`ChannelMetrics` from a kernel's ``[settled, ts, ess, ov, step]``."""
    settled, ts, ess, ov, step = (float(v) for v in out[:5])
    value = lambda v: None if math.isnan(v) else v  # noqa: E731
    if settled == kernels.NO_STEP:
        return ChannelMetrics(None, None, value(ess), None, step)
    return ChannelMetrics(settled == kernels.SETTLED, value(ts), value(ess), value(ov), step)


def summary(channels: Mapping[str, ChannelMetrics], scored: Iterable[str]) -> dict:
    """Table-3 style max/min over the scored channels that have a step.

    ``ts_max_s`` is ``None`` and ``all_settled`` False when any scored channel
    did not settle; ``ts_min_s`` is the fastest settled channel (``None`` if none).
    """
    scored = [c for c in scored if channels[c].settled is not None]
    ms = [channels[c] for c in scored]
    settled = [m.ts_s for m in ms if m.settled]
    all_settled = bool(ms) and len(settled) == len(ms)
    ess = [m.ess for m in ms if m.ess is not None]
    ov = [m.ov_pct for m in ms if m.ov_pct is not None]
    return dict(
        channels=scored,
        all_settled=all_settled,
        ts_max_s=max(settled) if all_settled else None,
        ts_min_s=min(settled) if settled else None,
        ess_max=max(ess) if ess else None,
        ess_min=min(ess) if ess else None,
        ov_max_pct=max(ov) if ov else None,
        ov_min_pct=min(ov) if ov else None,
    )


CHANNELS = ("theta", "alpha", "q", "mu")


def channel_signals(x: np.ndarray, r: np.ndarray) -> dict[str, tuple[np.ndarray, float]]:
    """``name -> (y(t), command)`` for the scored channels of a state history ``x`` (n, 3)."""
    with np.errstate(invalid="ignore"):  # inf - inf in a departed flight: NaN, scored as such
        mu = x[:, 2] - x[:, 0]
    return {
        "theta": (x[:, 2], float(r[2])),
        "alpha": (x[:, 0], float(r[0])),
        "q": (x[:, 1], float(r[1])),
        "mu": (mu, float(r[2] - r[0])),
    }


def score(t: np.ndarray, x: np.ndarray, r: np.ndarray, *, band_pct: float = 2.0, window_s: float = 2.0,
          scored: Iterable[str] = ("theta",)) -> dict:
    """Every channel's metrics and the summary, as plain JSON-ready dicts."""
    ch = {name: channel_metrics(t, y, ref, band_pct=band_pct, window_s=window_s)
          for name, (y, ref) in channel_signals(x, r).items()}
    return {"channels": {k: v.as_dict() for k, v in ch.items()}, "summary": summary(ch, scored)}
