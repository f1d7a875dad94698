"""Elevator deflection and rate limits: one implementation for the plant node and offline."""
from __future__ import annotations

import math

import numpy as np
import pytest

from hfv_control.sim.scenarios import run_parameters
from hfv_control.sim.offline import simulate
from hfv_plant.plant import PlantStepper, build_plant
from hfv_plant.actuator import Actuator
from spec_reference import ReferenceActuator


def test_limits_clip_the_rate_first_then_the_deflection():
    act = Actuator(limit_rad=0.01, step_rad=0.004)
    # rate: at most 0.004 from the last flown value
    np.testing.assert_array_equal(act.apply(np.array([0.02, -0.02, 0.001]), np.zeros(3)), [0.004, -0.004, 0.001])
    # deflection after rate: 0.009 + 0.004 -> 0.013 -> 0.01
    np.testing.assert_array_equal(act.apply(np.array([0.05]), np.array([0.009])), [0.01])
    # the order matters outside the limit (say it was just lowered live): rate first gives 0.01,
    # deflection first would give clip(0) = 0, then 0.016
    np.testing.assert_array_equal(act.apply(np.array([0.0]), np.array([0.02])), [0.01])
    assert Actuator(0.0, 0.0).active is False and act.active
    u = np.array([3.0])
    assert Actuator(0.0, 0.0).apply(u, np.zeros(1)) is u  # off: untouched


def test_from_params_converts_degrees_and_the_rate_per_period():
    p = run_parameters("paper_harsh", sets={"elevator_limit_deg": 2.0, "elevator_rate_limit_deg_s": 50.0})
    act = Actuator.from_params(p, 1_000_000)
    assert act.limit == math.radians(2.0)
    assert act.step == pytest.approx(math.radians(50.0) * 1e-3, rel=1e-15)


@pytest.mark.parametrize("law", ["hybrid", "indi_observer"])
def test_offline_flies_the_limited_elevator_like_the_plant(law):
    """Second computation: redo the actuator and the plant step by step from the recorded commands."""
    p = run_parameters("paper_harsh", law=law, sets={"duration_s": 1.0, "elevator_limit_deg": 0.1,
                                                      "elevator_rate_limit_deg_s": 1.0})
    run = simulate(p)
    act = Actuator.from_params(p, 1_000_000)
    stepper = PlantStepper(build_plant(p), p)
    flown = np.zeros(1)
    saturated = 0
    for k in range(len(run.t) - 1):
        flown = act.apply(run.u[k:k + 1], flown)
        saturated += flown[0] != run.u[k]
        assert run.u_applied[k] == flown[0]
        np.testing.assert_array_equal(stepper.step(run.x[k:k + 1], flown, run.d[k:k + 1])[0], run.x[k + 1])
    assert saturated > 100, "the limits must bite in this test"
    assert np.isnan(run.u_applied[-1])  # the last command is never flown
    assert np.all(np.abs(run.u_applied[:-1]) <= math.radians(0.1))
    assert np.all(np.abs(np.diff(np.concatenate([[0.0], run.u_applied[:-1]]))) <= math.radians(1.0) * 1e-3 + 1e-15)


def test_indi_increments_from_the_flown_elevator_so_a_saturated_command_does_not_wind_up():
    lim = math.radians(0.1)  # below the 0.135 deg the unlimited flight uses: it saturates
    p = run_parameters("paper_harsh", law="indi_observer", sets={"duration_s": 10.0, "elevator_limit_deg": 0.1})
    run = simulate(p)
    # one increment from what is flown: never far beyond the limit (docs/design.md section 2.5:
    # the command stays under 0.19 deg)
    assert np.nanmax(np.abs(run.u)) < 2.0 * lim
    # the same flight with the increment taken from its own last command (the windup)
    wound = simulate(dict(p, **{"indi.u_source": "command"}))
    # ... and from the law's model of the actuator (here the plant's): as from what is flown
    modelled = simulate(dict(p, **{"indi.u_source": "model"}))
    np.testing.assert_array_equal(modelled.u, run.u)
    # docs/design.md section 2.5: the wound-up command reaches 27 deg (270 limits), the overshoot
    # 42 % against 21 % from the flown elevator
    assert np.nanmax(np.abs(wound.u)) > 100.0 * lim
    assert run.score()["channels"]["theta"]["ov_pct"] < 0.6 * wound.score()["channels"]["theta"]["ov_pct"]


def test_the_observer_models_the_flown_elevator_so_saturation_is_not_a_disturbance():
    """With a 0.1 deg limit the hybrid saturates; dhat2 against d2 after 2 s, against the unlimited
    flight's: nearly as good with the flown elevator, ten times worse fed the commands."""
    def dhat2_error(run):
        return np.abs(run.dhat[2000:, 1] - run.d[2000:, 1]).max()

    free = simulate(run_parameters("paper_harsh", law="hybrid", sets={"duration_s": 10.0}))
    p = run_parameters("paper_harsh", law="hybrid", sets={"duration_s": 10.0, "elevator_limit_deg": 0.1})
    limited = simulate(p)
    assert np.sum(limited.u_applied[:-1] != limited.u[:-1]) > 1000  # a tenth of the flight saturated at least
    commanded = simulate(dict(p, **{"model.actuator": "none"}))  # the same flight, the observer fed the commands
    # docs/design.md section 6: 0.21 with the flown elevator, 2.1 fed the commands, 0.063 unlimited
    assert dhat2_error(limited) < 5.0 * dhat2_error(free)
    assert dhat2_error(commanded) > 20.0 * dhat2_error(free)


# --- the delay and the servo ---------------------------------------------------------------

def test_the_delay_flies_command_k_at_step_k_plus_n():
    from hfv_plant.actuator import Actuator
    act = Actuator(0.0, 0.0, delay_steps=3)
    flown = [act.fly(np.array([float(k + 1)]))[0] for k in range(8)]
    assert flown == [0.0, 0.0, 0.0, 1.0, 2.0, 3.0, 4.0, 5.0]


def test_the_servo_is_the_exact_second_order_step_response():
    """Bandwidth w, damping z, a unit command held: the elevator flown over period k is the
    closed-form step response at the period's end, 1 - exp(-z w t)(cos(wd t) + z/sqrt(1-z^2) sin(wd t))."""
    from hfv_plant.actuator import Actuator
    w, z, h = 60.0, 0.7, 1e-3
    act = Actuator(0.0, 0.0, bandwidth_rad_s=w, damping=z, h=h)
    wd = w * math.sqrt(1 - z * z)
    for k in range(200):
        t = (k + 1) * h
        want = 1 - math.exp(-z * w * t) * (math.cos(wd * t) + z / math.sqrt(1 - z * z) * math.sin(wd * t))
        assert act.fly(np.array([1.0]))[0] == pytest.approx(want, abs=1e-12)
    # a fast servo tends to the ideal actuator: critically damped, 1 - (1 + w h) e^{-w h} = 1 - 11 e^-10
    # after one period
    fast = Actuator(0.0, 0.0, bandwidth_rad_s=1e4, damping=1.0, h=h)
    assert fast.fly(np.array([1.0]))[0] == pytest.approx(1.0, abs=1e-3)


def test_the_limits_bound_the_servo():
    from hfv_plant.actuator import Actuator
    lim, rate, h = math.radians(1.0), math.radians(20.0), 1e-3
    act = Actuator(lim, rate * h, bandwidth_rad_s=100.0, damping=0.7, h=h, rate_rad_s=rate)
    flown = np.array([act.fly(np.array([math.radians(5.0)]))[0] for _ in range(500)])
    assert flown.max() <= lim and np.all(np.abs(np.diff(np.concatenate([[0.0], flown]))) <= rate * h + 1e-15)
    assert flown[-1] == lim


def test_defaults_leave_the_actuator_ideal():
    p = run_parameters("paper_harsh")
    from hfv_plant.actuator import Actuator
    act = Actuator.from_params(p, 1_000_000)
    assert not act.active
    u = np.array([0.3])
    assert act.fly(u) is not None and act.fly(u)[0] == 0.3


@pytest.mark.parametrize("sets", [
    {"elevator_delay_steps": 4},
    {"elevator_bandwidth_rad_s": 60.0, "elevator_damping": 0.7},
    {"elevator_limit_deg": 0.5, "elevator_rate_limit_deg_s": 40.0},
    {"elevator_delay_steps": 5, "elevator_bandwidth_rad_s": 60.0, "elevator_limit_deg": 0.5,
     "elevator_rate_limit_deg_s": 40.0},
    {"elevator_delay_steps": 2, "elevator_bandwidth_rad_s": 300.0, "elevator_damping": 0.3, "elevator_limit_deg": 0.3},
])
def test_the_actuator_follows_the_spec_reference(sets):
    """spec_reference.ReferenceActuator, written from docs/design.md section 3.1 (delay line, the
    servo's exact map, the rate then the deflection limit, the servo stopped against the stop),
    flies the same elevator for random commands around the limits, to rounding (1e-14 rad on
    commands of 1e-2 rad); the limits do bite, and with the servo on each time the deflection
    limit does, the servo is against its stop."""
    p = run_parameters("paper_harsh", sets=sets)
    act, ref = Actuator.from_params(p, 1_000_000), ReferenceActuator(p, 1e-3)
    rng = np.random.default_rng(5)
    commands = np.repeat(rng.normal(scale=math.radians(1.0), size=100), 10)  # held 10 periods each
    flown = np.array([act.fly(np.array([c]))[0] for c in commands])
    want = np.array([ref.fly(c) for c in commands])
    np.testing.assert_allclose(flown, want, rtol=0, atol=1e-14)
    assert np.ptp(flown) > math.radians(0.2)
    if p["elevator_limit_deg"]:
        assert np.sum(np.abs(want) == math.radians(p["elevator_limit_deg"])) > 50
    if p["elevator_rate_limit_deg_s"]:
        steps = np.abs(np.diff(np.concatenate([[0.0], want])))
        assert np.sum(np.isclose(steps, math.radians(p["elevator_rate_limit_deg_s"]) * 1e-3, rtol=1e-12)) > 20
