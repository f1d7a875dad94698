"""The adaptive laws behind a real actuator (docs/analysis.md, "Behind a real actuator"; issue 22):
pseudo-control hedging, leakage and the actuator-aware box, each tested on the mechanism it
cures. The thresholds are issue 22's goals; the campaign figures are in docs/scorecard.md."""
import numpy as np
import pytest

from hfv_kernels import K
from hfv_control.sim.offline import simulate_batch
from hfv_control.sim.scenarios import run_parameters

pytestmark = pytest.mark.filterwarnings("ignore::hfv_control.core.projection.ProjectionWarning")

SERVO = {"elevator_bandwidth_rad_s": 60.0}  # paper_realistic's servo, alone
#: paper_realistic's sensor noise (config/paper_realistic.yaml), without its delays
NOISE = {"sensor.noise_std": (3.5e-3, 1.15e-3, 3.5e-4), "sensor.qdot_noise_std": 1.63}


def fly(scenario, law, seeds=1, record="full", **sets):
    p = run_parameters(scenario, law=law, sets=sets)
    return simulate_batch([dict(p, seed=s) for s in range(seeds)], record=record)


def departed(batch):
    return batch.theta_results[:, K.R_DEPARTED]


@pytest.mark.parametrize("scenario", ["paper_ideal", "paper_harsh"])
@pytest.mark.parametrize("law", ["adaptive", "hybrid", "paper_literal"])
def test_hedging_is_nothing_behind_an_ideal_actuator(scenario, law):
    """The paper's scenarios fly the same bits with hedging on (the default) and off."""
    on = fly(scenario, law, seeds=2, duration_s=3.0)
    off = fly(scenario, law, seeds=2, duration_s=3.0, **{"adaptive.hedging": False})
    for name in ("x", "u", "dhat", "theta1", "theta2", "xm"):
        assert np.array_equal(getattr(on, name), getattr(off, name), equal_nan=True), name
    assert np.array_equal(on.theta_results, off.theta_results, equal_nan=True)


def test_the_servo_alone_departs_the_unhedged_law_and_not_the_hedged_one():
    """paper_harsh with the 60 rad/s servo, no noise: the lag read as a parameter error winds
    Theta1 up until the frozen loop is unstable (departed in under 1 s); hedged, the adaptation
    hardly moves."""
    hedged = fly("paper_harsh", "hybrid", seeds=3, **SERVO)
    assert np.all(np.isnan(departed(hedged)))
    assert np.max(np.abs(hedged.theta1)) < 1e-3
    assert np.max(np.abs(hedged.theta2 - 1.0)) < 1e-2
    bare = fly("paper_harsh", "hybrid", seeds=3, record="theta", **SERVO, **{"adaptive.hedging": False})
    assert np.all(departed(bare) < 1.0)
    # the adaptive law (no observer) departs too, later; hedged it flies
    assert np.all(np.isfinite(departed(fly("paper_harsh", "adaptive", record="theta", **SERVO,
                                           **{"adaptive.hedging": False}))))
    assert np.all(np.isnan(departed(fly("paper_harsh", "adaptive", record="theta", **SERVO))))


def test_noise_drifts_theta2_to_its_bound_without_leakage():
    """Hedged behind paper_realistic's actuator, the adaptation has nothing to learn without noise;
    the noise in both e1 and u_ndi drives Theta2 to the projection's bound; the scenario's
    sigma-modification holds it within 1 % of 1."""
    quiet = fly("paper_realistic", "hybrid", **{"sensor.noise_std": (0.0, 0.0, 0.0), "sensor.qdot_noise_std": 0.0,
                                                "adaptive.sigma": 0.0})
    assert np.max(np.abs(quiet.theta2 - 1.0)) < 1e-3
    p = run_parameters("paper_realistic", law="hybrid")
    drift = fly("paper_realistic", "hybrid", **{"adaptive.sigma": 0.0})
    assert drift.theta2[-1, 0] > p["adaptive.theta2_max"] - 0.02
    leaky = fly("paper_realistic", "hybrid")
    assert np.max(np.abs(leaky.theta2 - 1.0)) < 1e-2


def test_paper_realistic_hybrid_flies_every_seed_as_well_as_frozen():
    """issue 22's goals, 50 seeds with the scenario's defaults: none diverges (21 did unhedged), the
    median ess within 1.1 times that of the hybrid with its adaptation frozen, overshoot <= 10 %."""
    adapted = fly("paper_realistic", "hybrid", seeds=50, record="theta").theta_results
    frozen = fly("paper_realistic", "hybrid", seeds=50, record="theta",
                 **{"adaptive.r1": (0.0, 0.0, 0.0), "adaptive.r2": 0.0}).theta_results
    assert np.all(np.isnan(adapted[:, K.R_DEPARTED]))
    assert np.median(adapted[:, K.R_ESS]) <= 1.1 * np.median(frozen[:, K.R_ESS])
    assert np.max(adapted[:, K.R_OV]) <= 10.0


def test_paper_harsh_with_realistic_noise_settles_with_the_realistic_leakage():
    """The theta band is 1.14e-3 rad; unleaked, the noise-driven adaptation leaves it in 15 of 20 seeds."""
    sigma = run_parameters("paper_realistic")["adaptive.sigma"]
    settled = fly("paper_harsh", "hybrid", seeds=20, record="theta", **NOISE,
                  **{"adaptive.sigma": sigma}).theta_results[:, K.R_SETTLED] == K.SETTLED
    assert settled.sum() >= 19


@pytest.mark.parametrize("law", ["adaptive", "hybrid"])
def test_a_delay_the_law_knows_of_is_hedged(law):
    """paper_ideal with a transport delay in the law's actuator model (model.actuator: plant): the
    hedged law settles with every delay up to 80 periods; unhedged it does not at 80 (nor from 25:
    docs/analysis.md)."""
    p = run_parameters("paper_ideal", law=law)
    for n in range(81):  # one batch a delay: the law's model is each run's actuator
        res = simulate_batch([dict(p, elevator_delay_steps=n)], record="theta").theta_results
        assert res[0, K.R_SETTLED] == K.SETTLED, n
    res = simulate_batch([dict(p, elevator_delay_steps=80, **{"adaptive.hedging": False})],
                         record="theta").theta_results
    assert res[0, K.R_SETTLED] != K.SETTLED
