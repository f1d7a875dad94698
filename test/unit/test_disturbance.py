"""Disturbance profiles against docs/design.md section 1 / paper 4.2."""
import math

import numpy as np
import pytest

from hfv_control.core.specs import SCHEMA
from hfv_plant.disturbance import Disturbance, disturbance_from_params

TIMES = (0.0, 0.3, 1.0, math.pi / 2, 7.25, 19.999)


def closed_form(t):
    """The paper's profile (its section 4.2; docs/design.md section 1.5)."""
    return np.array([0.05 * math.sin(0.1 * t), 0.1 * math.sin(t), 0.1 * math.sin(10 * t)])


@pytest.mark.parametrize("t", TIMES)
def test_paper_profile_closed_form(t):
    np.testing.assert_allclose(Disturbance.paper()(t), closed_form(t), rtol=1e-14, atol=1e-17)
    np.testing.assert_allclose(Disturbance.paper(scale=2.5)(t), 2.5 * closed_form(t), rtol=1e-14, atol=1e-17)


def test_paper_profile_from_parameters_and_phase():
    p = SCHEMA.defaults()
    assert p["disturbance.profile"] == "paper"
    d = disturbance_from_params(p)
    for t in TIMES:
        np.testing.assert_allclose(d(t), closed_form(t), rtol=1e-14, atol=1e-17)
    ph = (0.5, -1.0, 2.0)
    d = disturbance_from_params(dict(p, **{"disturbance.phase_rad": ph}))
    t = 3.3
    want = [0.05 * math.sin(0.1 * t + 0.5), 0.1 * math.sin(t - 1.0), 0.1 * math.sin(10 * t + 2.0)]
    np.testing.assert_allclose(d(t), want, rtol=1e-14)


def test_none_is_zero():
    for t in TIMES:
        out = Disturbance.none()(t)
        assert out.shape == (3,)
        np.testing.assert_array_equal(out, 0.0)
    p = SCHEMA.defaults()
    for over in ({"disturbance.profile": "none"}, {"disturbance.enabled": False}):
        d = disturbance_from_params(dict(p, **over))
        np.testing.assert_array_equal(d(1.0), 0.0)


def test_custom_with_bias_start_and_scale():
    p = dict(SCHEMA.defaults(), **{
        "disturbance.profile": "custom",
        "disturbance.amplitude": (0.01, 0.02, 0.0),
        "disturbance.frequency_rad_s": (2.0, 0.0, 5.0),
        "disturbance.phase_rad": (0.0, 0.3, 0.0),
        "disturbance.bias": (0.003, -0.04, 0.05),
        "disturbance.start_s": 1.5,
        "disturbance_scale": 2.0,
    })
    d = disturbance_from_params(p)
    np.testing.assert_array_equal(d(0.0), 0.0)
    np.testing.assert_array_equal(d(1.4999), 0.0)
    for t in (1.5, 2.0, 10.0):
        want = 2.0 * np.array([0.003 + 0.01 * math.sin(2 * t), -0.04 + 0.02 * math.sin(0.3), 0.05])
        np.testing.assert_allclose(d(t), want, rtol=1e-14, atol=1e-17)


def test_a_batch_evaluates_each_runs_phases():
    """The compiled batch d(t): one row per run, its own phases; zeros before the start."""
    from hfv_plant.disturbance import disturbance_cfgs
    from hfv_kernels.step import disturbance_batch

    phases = np.random.default_rng(0).uniform(-3, 3, size=(5, 3))
    p = SCHEMA.defaults()
    ps = [dict(p, **{"disturbance.phase_rad": tuple(ph)}) for ph in phases]
    out = np.empty((5, 3))
    disturbance_batch(disturbance_cfgs(ps), 2.0, out)
    for i in range(5):
        want = [0.05 * math.sin(0.2 + phases[i, 0]), 0.1 * math.sin(2.0 + phases[i, 1]),
                0.1 * math.sin(20.0 + phases[i, 2])]
        np.testing.assert_allclose(out[i], want, rtol=1e-13)
    late = [dict(q, **{"disturbance.start_s": 5.0}) for q in ps]
    disturbance_batch(disturbance_cfgs(late), 1.0, out)
    np.testing.assert_array_equal(out, 0.0)
