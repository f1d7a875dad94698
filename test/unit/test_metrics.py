"""Metrics (docs/design.md section 4) on analytic signals."""
import math

import numpy as np
import pytest

from hfv_plant.metrics import ChannelMetrics, channel_metrics, channel_signals, score, summary

H = 1e-3
T = np.arange(20001) * H  # 0 .. 20 s


def brute_force_ts(t, e, band):
    """First sample after which |e| <= band for the rest of the run (None if never)."""
    inside = np.abs(e) <= band
    for k in range(len(t)):
        if inside[k:].all():
            return float(t[k])
    return None


@pytest.mark.parametrize("a", [0.5, 2.0, 7.3])
@pytest.mark.parametrize("amp", [1.0, -0.057])
def test_first_order_step_settles_at_ln50_over_a(a, amp):
    y = amp * (1.0 - np.exp(-a * T))
    m = channel_metrics(T, y, amp)
    assert m.settled is True
    ts = math.log(50.0) / a
    assert ts <= m.ts_s < ts + H + 1e-12
    assert m.ov_pct == 0.0
    assert m.step == pytest.approx(amp)
    # ess: max |e| over the last 2 s is |e(18 s)|
    assert m.ess == pytest.approx(abs(amp) * math.exp(-a * 18.0), rel=1e-9)


def test_band_is_a_parameter():
    a = 2.0
    y = 1.0 - np.exp(-a * T)
    m = channel_metrics(T, y, 1.0, band_pct=5.0)
    ts = math.log(20.0) / a
    assert ts <= m.ts_s < ts + H + 1e-12


def test_leaving_the_band_at_the_end_is_not_settled():
    y = 1.0 - np.exp(-2.0 * T)
    y[-1] = 1.05  # out of the 2 % band on the last sample
    m = channel_metrics(T, y, 1.0)
    assert m.settled is False and m.ts_s is None
    assert m.ov_pct == pytest.approx(5.0)
    # a slow ramp that never gets there
    m = channel_metrics(T, 0.5 * T / 20.0, 1.0)
    assert m.settled is False and m.ts_s is None and m.ov_pct == 0.0
    assert m.ess == pytest.approx(1.0 - 0.5 * 18.0 / 20.0, rel=1e-9)


def test_a_limit_cycle_through_the_band_is_not_settled_whatever_its_last_sample():
    """A channel swinging through the band (5 % of the step, the band 2 %) is inside it at
    t = 20 s, where the sine crosses zero: inside at the last sample, it was counted as settled
    at 20.00 s before (paper_realistic's limit-cycling flights, 68 % of indi_observer's seeds)."""
    y = 1.0 - np.exp(-3.0 * T) + 0.05 * np.sin(2.0 * np.pi * T) * (T > 5.0)
    assert abs(y[-1] - 1.0) <= 0.02  # the last sample is inside the band
    m = channel_metrics(T, y, 1.0)
    assert m.settled is False and m.ts_s is None
    assert m.ess == pytest.approx(0.05, rel=1e-3)  # the window's largest error: 2.5 x the band


@pytest.mark.parametrize("enters_s,settled", [(17.5, True), (18.5, False), (19.999, False)])
def test_settled_means_within_the_band_over_the_whole_steady_state_window(enters_s, settled):
    """The window is the last 2 s (metrics.ess_window_s): a channel that enters the band for good
    at 17.5 s settles there; one that enters at 18.5 s, or only at the last sample, has not been
    shown to stay (its ess, taken over the window, is outside the band)."""
    y = np.where(T < enters_s, 0.9, 1.0)
    m = channel_metrics(T, y, 1.0, window_s=2.0)
    assert m.settled is settled
    if settled:
        assert m.ts_s == brute_force_ts(T, y - 1.0, 0.02) and m.ess == 0.0
    else:
        assert m.ts_s is None and m.ess == pytest.approx(0.1)


def test_a_window_as_long_as_the_run_is_never_settled():
    """A 2 s window over a 2 s flight holds the initial error (the whole step): not settled."""
    t = T[:2001]
    m = channel_metrics(t, 1.0 - np.exp(-5.0 * t), 1.0, window_s=2.0)
    assert m.settled is False and m.ess == 1.0


def test_ts_is_after_the_last_excursion():
    y = 1.0 - np.exp(-3.0 * T)
    y[(T > 9.0) & (T < 9.5)] = 0.9  # a temporary excursion out of the band
    m = channel_metrics(T, y, 1.0)
    assert m.settled is True
    assert m.ts_s == pytest.approx(9.5, abs=H + 1e-12)
    assert m.ts_s == brute_force_ts(T, y - 1.0, 0.02)


def test_ts_matches_brute_force_on_a_noisy_signal():
    rng = np.random.default_rng(0)
    t = np.arange(3001) * 1e-2
    y = 1 - np.exp(-0.4 * t) * np.cos(2 * t) + rng.normal(scale=0.004, size=t.size)
    m = channel_metrics(t, y, 1.0)
    assert m.ts_s == brute_force_ts(t, y - 1.0, 0.02)


@pytest.mark.parametrize("zeta", [0.1, 0.3, 0.5, 0.7])
def test_second_order_overshoot(zeta):
    wn = 3.0
    t = np.arange(200001) * 1e-4
    wd = wn * math.sqrt(1 - zeta ** 2)
    step = 0.057
    y = step * (1 - np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta / math.sqrt(1 - zeta ** 2) * np.sin(wd * t)))
    m = channel_metrics(t, y, step)
    ov = math.exp(-zeta * math.pi / math.sqrt(1 - zeta ** 2)) * 100.0
    assert m.ov_pct == pytest.approx(ov, abs=1e-4)
    assert m.settled is True
    # classical envelope bound: |e| <= step e^{-zeta wn t} / sqrt(1-zeta^2)
    assert m.ts_s <= math.log(50.0 / math.sqrt(1 - zeta ** 2)) / (zeta * wn) + 1e-4
    assert m.ts_s == brute_force_ts(t, y - step, 0.02 * step)


def test_negative_step_overshoot_sign():
    y = -1.0 * (1 - np.exp(-T) * np.cos(3 * T))  # undershoots -1 (overshoot of a negative step)
    m = channel_metrics(T, y, -1.0)
    assert m.step == -1.0
    assert m.ov_pct == pytest.approx(100 * np.max(-(y + 1.0)), rel=1e-12)
    assert m.ov_pct > 30.0  # e^{-t} cos 3t swings to about -e^{-pi/3} = -0.35 near t = pi/3


def test_ess_window():
    y = np.full_like(T, 1.0)
    y[0] = 0.0
    y[T < 15.0] += 0.01
    y[T >= 15.0] += 0.001 * np.sin(7 * T[T >= 15.0])
    assert channel_metrics(T, y, 1.0).ess == pytest.approx(np.max(np.abs(y[T >= 18.0] - 1.0)))
    assert channel_metrics(T, y, 1.0).ess <= 0.001
    assert channel_metrics(T, y, 1.0, window_s=6.0).ess == pytest.approx(0.01)


def test_zero_step_channel_is_regulation():
    y = 0.003 * np.sin(T)
    m = channel_metrics(T, y, 0.0)
    assert m.settled is None and m.ts_s is None and m.ov_pct is None
    assert m.step == 0.0
    assert m.ess == pytest.approx(np.max(np.abs(y[T >= 18.0])))


def test_non_finite_signal_is_not_settled():
    y = 1 - np.exp(-T)
    y[5000:] = np.nan
    m = channel_metrics(T, y, 1.0)
    # diverged: not settled, and no error number (JSON has no Infinity)
    assert m.settled is False and m.ts_s is None and m.ess is None and m.ov_pct is None


def cm(settled, ts, ess, ov, step=1.0):
    return ChannelMetrics(settled, ts, ess, ov, step)


def test_summary_max_min_with_one_unsettled_channel():
    ch = {"theta": cm(True, 2.0, 1e-3, 5.0), "alpha": cm(False, None, 3e-2, 12.0),
          "q": cm(None, None, 7.0, None, 0.0), "mu": cm(True, 4.0, 2e-4, 1.0)}
    s = summary(ch, ["theta", "alpha", "q", "mu"])
    assert s["channels"] == ["theta", "alpha", "mu"]  # the regulation channel drops out
    assert s["all_settled"] is False
    assert s["ts_max_s"] is None                      # "not settled" is a state, not a number
    assert s["ts_min_s"] == 2.0
    assert s["ess_max"] == 3e-2 and s["ess_min"] == 2e-4
    assert s["ov_max_pct"] == 12.0 and s["ov_min_pct"] == 1.0
    s = summary(ch, ["theta", "mu"])
    assert s["all_settled"] is True and s["ts_max_s"] == 4.0 and s["ts_min_s"] == 2.0
    assert s["ess_max"] == 1e-3 and s["ov_min_pct"] == 1.0
    s = summary(ch, ["alpha"])
    assert s["all_settled"] is False and s["ts_max_s"] is None and s["ts_min_s"] is None
    s = summary(ch, ["q"])
    assert s["channels"] == [] and s["all_settled"] is False and s["ess_max"] is None


def test_score_channels():
    r = np.array([0.01, 0.0, 0.05])
    x = np.c_[r[0] * (1 - np.exp(-5 * T)), 0.001 * T * np.exp(-T), r[2] * (1 - np.exp(-2 * T))]
    sig = channel_signals(x, r)
    np.testing.assert_array_equal(sig["mu"][0], x[:, 2] - x[:, 0])
    assert sig["mu"][1] == pytest.approx(0.04)  # mu's command theta_c - alpha_c
    out = score(T, x, r, scored=("theta", "alpha"))
    ch = out["channels"]
    assert set(ch) == {"theta", "alpha", "q", "mu"}
    assert ch["theta"]["ts_s"] == pytest.approx(math.log(50) / 2, abs=H + 1e-12)
    assert ch["alpha"]["ts_s"] == pytest.approx(math.log(50) / 5, abs=H + 1e-12)
    assert ch["q"]["settled"] is None  # q(0) = q_c: no step
    assert ch["q"]["ess"] == pytest.approx(0.001 * 18 * math.exp(-18))
    assert out["summary"]["ts_max_s"] == ch["theta"]["ts_s"]
    assert out["summary"]["ts_min_s"] == ch["alpha"]["ts_s"]


def test_a_channel_departs_at_its_first_error_past_one_radian_whatever_follows():
    """One definition of departed (hfv_plant.metrics.diverged, the plant, every table and the
    campaigns): the first sample whose error exceeds DIVERGED_RAD, or that is not finite. An
    exponential divergence e(t) = 0.01 exp(5 t) passes 1 rad at t = ln(100) / 5 = 0.921 s."""
    from hfv_plant.metrics import DIVERGED_RAD, diverged
    assert DIVERGED_RAD == 1.0  # docs/design.md section 4: diverged past 1 rad
    e = 0.01 * np.exp(5.0 * T[:2001])
    m = channel_metrics(T[:2001], 0.05 + e, 0.05)
    t_cross = math.log(100.0) / 5.0
    assert t_cross <= m.departed_s < t_cross + H + 1e-12 and diverged(m) and diverged(m.as_dict())
    # back inside afterwards: still departed (the flight left the envelope)
    y = np.where((T > 1.0) & (T < 1.5), 2.0, 0.05 * (1.0 - np.exp(-5.0 * T)))
    m = channel_metrics(T, y, 0.05)
    assert m.departed_s == pytest.approx(1.0 + H) and diverged(m)
    # a NaN departs at its sample; a bounded flight never does
    y = np.full(T.shape, 0.05)
    y[300] = np.nan
    assert channel_metrics(T, y, 0.05).departed_s == pytest.approx(0.3)
    m = channel_metrics(T, 0.05 * (1.0 - np.exp(-2.0 * T)), 0.05)
    assert m.departed_s is None and not diverged(m)
