"""The sensor models: delay, bias and white noise per channel, and qdot's own."""
from __future__ import annotations

import numpy as np
import pytest

from hfv_control.sim.scenarios import run_parameters
from hfv_plant.sensors import Sensors, noise_key
import spec_reference as spec


def params(**sets):
    return run_parameters("paper_harsh", sets=sets)


def test_ideal_sensors_pass_the_truth_through_exactly():
    s = Sensors(params())
    assert not s.on
    x = np.array([[0.1, -0.2, 0.3]])
    xm, q = s.measure(0, x, 1.5)
    assert np.array_equal(xm, x) and q == 1.5


def test_delay_and_bias():
    s = Sensors(params(**{"sensor.delay_steps": 2, "sensor.bias": [0.01, 0.0, -0.02], "sensor.qdot_delay_steps": 1}))
    xs = [np.array([[k, 10.0 * k, 100.0 * k]]) for k in range(6)]
    got = [s.measure(k, xs[k], float(k)) for k in range(6)]
    for k, (xm, q) in enumerate(got):
        j = max(k - 2, 0)  # x_{k-2}; x_0 before there is one
        np.testing.assert_array_equal(xm[0], xs[j][0] + np.array([0.01, 0.0, -0.02]))
        assert q == float(max(k - 1, 0))


def test_noise_is_white_gaussian_with_its_std_and_its_own_stream():
    std = [1e-3, 2e-3, 3e-3]
    p = params(**{"sensor.noise_std": std, "sensor.qdot_noise_std": 0.5, "seed": 4})
    s = Sensors(p)
    n = 20000
    draws = np.array([s.measure(k, np.zeros((1, 3)), 0.0)[0][0] for k in range(n)])
    # 20000 draws: the sample std's standard error is 1/sqrt(2n) = 0.5 %, the mean's std/sqrt(n), a
    # correlation's 1/sqrt(n) = 0.007; the bounds are 4 to 6 of them
    np.testing.assert_allclose(draws.std(axis=0), std, rtol=0.03)
    assert np.all(np.abs(draws.mean(axis=0)) < 4 * np.array(std) / np.sqrt(n))
    # independent channels, white in time
    assert abs(np.corrcoef(draws[:, 0], draws[:, 1])[0, 1]) < 0.03
    assert abs(np.corrcoef(draws[1:, 0], draws[:-1, 0])[0, 1]) < 0.03
    # the same seed draws the same numbers; another seed others
    again = Sensors(p)
    np.testing.assert_array_equal(again.measure(0, np.zeros((1, 3)), 0.0)[0][0], draws[0])
    other = Sensors(dict(p, seed=5))
    assert not np.array_equal(other.measure(0, np.zeros((1, 3)), 0.0)[0][0], draws[0])
    assert noise_key(4) != noise_key(5)


def test_the_truth_is_scored_and_the_measurements_recorded_offline():
    from hfv_control.sim.offline import simulate
    p = run_parameters("paper_ideal", law="nominal", sets={"duration_s": 6.0, "sensor.noise_std": [0.0, 0.0, 1e-3]})
    run = simulate(p)
    assert np.std(run.x_meas[:, 2] - run.x[:, 2]) == pytest.approx(1e-3, rel=0.1)  # the std set, 6001 draws
    # on the truth, not on the noisy measurement: the noise alone reaches about 3.5 std (3.5e-3)
    # over the window's 2001 samples
    assert run.score()["channels"]["theta"]["ess"] < 3e-3


@pytest.mark.parametrize("seed", [0, 4, 123456789, 2 ** 40 + 1])
def test_noise_draws_are_the_spec_splitmix_box_muller_bit_for_bit(seed):
    """Second computation: splitmix64 in Python integers, Box-Muller (spec_reference.gauss). Unit
    standard deviations, no bias, no delay and a zero truth make the measurement the draw itself
    (0 + 1 * w), so every draw is compared, every channel, from step 0 to past 2^32."""
    assert int(noise_key(seed)) == spec.noise_key(seed)
    s = Sensors(params(**{"sensor.noise_std": [1.0, 1.0, 1.0], "sensor.qdot_noise_std": 1.0, "seed": seed}))
    key = spec.noise_key(seed)
    for k in [*range(300), 2 ** 32 - 1, 2 ** 32, 2 ** 33 + 7]:
        y, q = s.measure(k, np.zeros((1, 3)), 0.0)
        assert [*y[0], q] == [spec.gauss(key, k, ch) for ch in range(4)], k


def test_the_sensors_follow_the_spec_reference():
    """Every model on (delays, bias, noise, qdot's own delay and noise) on a random truth:
    spec_reference.ReferenceSensors, written from docs/design.md section 3.1, gives the same
    measurements to rounding (the same additions in the same order: 1e-15 of values near 1)."""
    p = params(**{"sensor.noise_std": [3.5e-3, 1.15e-3, 3.5e-4], "sensor.bias": [1e-3, -2e-3, 5e-4],
                  "sensor.delay_steps": 3, "sensor.qdot_noise_std": 1.63, "sensor.qdot_delay_steps": 2, "seed": 9})
    s, ref = Sensors(p), spec.ReferenceSensors(p)
    rng = np.random.default_rng(2)
    for k in range(200):
        x, qd = rng.normal(size=3), float(rng.normal())
        y, q = s.measure(k, x[None], qd)
        y_ref, q_ref = ref.measure(k, x, qd)
        np.testing.assert_allclose(y[0], y_ref, rtol=0, atol=1e-15)
        assert q == pytest.approx(q_ref, rel=0, abs=1e-15)
