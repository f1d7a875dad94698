"""Tracking metrics of a flight (the truth's theta, alpha, q and mu against their commands).

Per channel, with ``e = y - r`` and ``step = r - y(0)``:

- ``ts``: the first time after which ``|e| <= band% * |step|`` for the rest of
  the run. A channel is *settled* only if it is within the band over the whole
  steady-state window (the last ``window`` seconds, where ``ess`` is taken, so a
  settled channel has ``ess`` within the band); one outside the band anywhere in
  that window, at the end or passing through (a limit cycle), is *not settled*
  (``settled=False``, ``ts=None``), never a number;
- ``ess``: ``max |e|`` over the last ``window`` seconds;
- ``ov``: overshoot beyond the command, in % of the step (0 if none);
- ``departed``: the time of the first sample whose error exceeds ``DIVERGED_RAD`` (1 rad, or
  rad/s), or that is not finite; ``None`` if none. A channel that departed is *diverged* in every
  table, whatever it did after, and the plant ends a flight there.

A channel with no step (``r == y(0)``, a regulation channel) has no settling
time or overshoot: ``settled``, ``ts`` and ``ov`` are ``None``.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Iterable, Mapping

import math

import numpy as np

from hfv_kernels import K as kernels

def __getattr__(name: str):
    if name == "DIVERGED_RAD":
        #: The error (rad; rad/s for q) past which a channel has departed: the compiled metrics'
        #: constant (hfv_kernels.step.DEPARTED_RAD), read from there so that it is written once.
        return float(kernels.DEPARTED_RAD)
    raise AttributeError(name)


def diverged(m) -> bool:
    """The channel's metrics (:class:`ChannelMetrics` or its dict) say it departed: its error
    exceeded ``DIVERGED_RAD`` or it became non-finite at some sample."""
    return (m.departed_s if isinstance(m, ChannelMetrics) else m.get("departed_s")) is not None


@dataclass(frozen=True)
class ChannelMetrics:
    settled: bool | None
    ts_s: float | None
    ess: float | None
    ov_pct: float | None
    step: float
    departed_s: float | None = None

    def as_dict(self) -> dict:
        return asdict(self)


def channel_metrics(t: np.ndarray, y: np.ndarray, r: float, *, band_pct: float = 2.0,
                    window_s: float = 2.0) -> ChannelMetrics:
    """Metrics of one channel ``y(t)`` tracking the constant command ``r`` (the compiled
    :func:`hfv_kernels.step.track_series`; the campaigns stream the same functions)."""
    out = np.empty(int(kernels.TRACK_SIZE))
    kernels.track_series(np.ascontiguousarray(t, dtype=float), np.ascontiguousarray(y, dtype=float), float(r),
                         float(band_pct), float(window_s), np.empty(int(kernels.T_SIZE)), out)
    return from_kernel(out)


def from_kernel(out: np.ndarray) -> ChannelMetrics:
    """A :class:`ChannelMetrics` from a kernel's results (``hfv_kernels.step.R_*``)."""
    k = kernels
    settled, ts, ess, ov, step, departed = (float(out[i]) for i in (k.R_SETTLED, k.R_TS, k.R_ESS, k.R_OV, k.R_STEP,
                                                                     k.R_DEPARTED))
    value = lambda v: None if math.isnan(v) else v  # noqa: E731
    if settled == k.NO_STEP:
        return ChannelMetrics(None, None, value(ess), None, step, value(departed))
    return ChannelMetrics(settled == k.SETTLED, value(ts), value(ess), value(ov), step, value(departed))


def summary(channels: Mapping[str, ChannelMetrics], scored: Iterable[str]) -> dict:
    """Table-3 style max/min over the scored channels that have a step.

    ``ts_max_s`` is ``None`` and ``all_settled`` False when any scored channel
    did not settle; ``ts_min_s`` is the fastest settled channel (``None`` if none).
    """
    scored = [c for c in scored if channels[c].settled is not None]
    ms = [channels[c] for c in scored]
    settled = [m.ts_s for m in ms if m.settled and m.ts_s is not None]  # a settled channel has its ts
    all_settled = bool(ms) and len(settled) == len(ms)
    ess = [m.ess for m in ms if m.ess is not None]
    ov = [m.ov_pct for m in ms if m.ov_pct is not None]
    departed = [m.departed_s for m in ms if m.departed_s is not None]
    return dict(
        channels=scored,
        departed_s=min(departed) if departed else None,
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


def withhold(scored: dict) -> None:
    """Take the numbers out of a :func:`score` result (in place) whose flight cannot be trusted as
    a whole (incomplete, or not flown in real time): no settling time, verdict or error; whether a
    channel departed stays (that is a fact of the part flown)."""
    for ch in scored["channels"].values():
        ch.update(settled=None, ts_s=None, ess=None, ov_pct=None)
    scored["summary"] = {k: (v if k in ("channels", "departed_s") else None) for k, v in scored["summary"].items()}
    scored["summary"]["all_settled"] = False
