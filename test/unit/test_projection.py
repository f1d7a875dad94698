"""The projection box's corners, frozen (hfv_control.core.projection): the numpy loop against
the analysis's python-control loop, which test_analysis checks against the simulator."""
import itertools
import json
import warnings

import control
import numpy as np
import pytest

from hfv_control.core.laws import Law, box_check, frozen_loop, make_controller
from hfv_control.core.projection import ProjectionWarning, check_box
from hfv_control.sim import analysis
from hfv_control.sim.scenarios import run_parameters
from hfv_control.tools import analyze as cli
from hfv_plant.model import nominal_model

pytestmark = pytest.mark.filterwarnings("ignore::hfv_control.core.projection.ProjectionWarning")

LOOPS = [
    ("paper_realistic", "hybrid", {}),
    ("paper_realistic", "adaptive", {}),
    ("paper_harsh", "hybrid", {"observer.form": "paper", "elevator_bandwidth_rad_s": 60.0}),
    ("paper_harsh", "hybrid", {"control_rate_hz": 500.0, "physics_substeps": 3, "cascade.dhat_dot_tau_steps": 5.0,
                               "observer.phi": [1.0, 3.0, 0.5], "elevator_delay_steps": 3}),
    ("paper_harsh", "hybrid", {"elevator_bandwidth_rad_s": 60.0, "model.actuator": "custom",
                               "model.elevator_bandwidth_rad_s": 40.0, "model.elevator_delay_steps": 2}),
]


def controller(scenario, law, sets=None):
    p = run_parameters(scenario, law=law, sets=sets or {})
    return p, make_controller(p, *nominal_model(p))


def box(p, c):
    return box_check(p, *nominal_model(p), c)


def python_control_radius(p, theta):
    """The analysis's discrete loop on the law's own model (the truth set to the nominal)."""
    nominal = {**p, "iy_ratio": 1.0, "delta_mu_deg": 0.0}
    loop = analysis.build_loop(nominal, "discrete", theta=theta).open_loop
    return float(np.max(np.abs(control.feedback(loop, 1).poles())))


@pytest.mark.parametrize("scenario,law,sets", LOOPS)
def test_frozen_loop_is_the_analysis_loop(scenario, law, sets):
    p, c = controller(scenario, law, sets)
    loop = frozen_loop(p, *nominal_model(p), c)
    for theta in (((0.0, 0.0, 0.0), 1.0), ((0.01, -0.002, 0.003), 0.7), ((0.05, 0.001, -0.01), 1.5),
                  ((-0.3, -0.05, -0.2), 2.0)):
        assert loop.radius(*theta) == pytest.approx(python_control_radius(p, theta), rel=1e-9), theta


def test_paper_literal_frozen_at_the_start_keeps_its_free_integrator():
    """No margins for paper_literal (docs/analysis.md): with Theta1 = 0 theta is not fed back, a pole
    at z = 1; Theta1_theta feeds it back and moves it (inside with negative feedback)."""
    p, c = controller("paper_ideal", "paper_literal")
    loop = frozen_loop(p, *nominal_model(p), c)
    assert loop.radius((0.0, 0.0, 0.0), 1.0) == pytest.approx(1.0, abs=1e-12)
    assert loop.radius((0.0, 0.0, -0.01), 1.0) < 1.0 < loop.radius((0.0, 0.0, 0.01), 1.0)


def test_the_paper_box_is_not_frozen_stable_even_behind_an_ideal_actuator():
    """|Theta1_i| <= 1 lets Theta1_theta reach +1: positive theta feedback 40 times the cascade's own
    (w_q w_theta / B0[1] = 40 / 1619 rad per rad), an unstable loop with any actuator."""
    for law in ("adaptive", "hybrid"):
        p, c = controller("paper_ideal", law)
        checked = box(p, c)
        assert not checked.stable
        theta1, theta2, radius = checked.worst
        assert theta1[2] == 1.0 and radius > 1.0
        assert len(checked.corners) == 16 and radius == max(checked.radii)
        # the cascade's theta gain bounds Theta1_theta: 1.01 of it already turns the static loop
        b1, wq, wt = nominal_model(p)[1][1], p["cascade.w_q"], p["cascade.w_theta"]
        edge = wq * wt / b1
        assert check_box(frozen_loop(p, *nominal_model(p), c), (0.0, 0.0, 0.99 * edge), (1.0, 1.0)).stable
        assert not check_box(frozen_loop(p, *nominal_model(p), c), (0.0, 0.0, 1.01 * edge), (1.0, 1.0)).stable


@pytest.mark.parametrize("law", ["adaptive", "hybrid"])
def test_paper_realistic_box_is_frozen_stable_inside_too(law):
    """Its corners (what every law checks) and a grid of its inside (stability is not convex in the
    gains, so the corners alone do not prove the box)."""
    p, c = controller("paper_realistic", law)
    assert box(p, c).stable
    loop = frozen_loop(p, *nominal_model(p), c)
    m, lo, hi = np.array(p["adaptive.theta1_max"]), p["adaptive.theta2_min"], p["adaptive.theta2_max"]
    for s in itertools.product((-1.0, -0.5, 0.0, 0.5, 1.0), repeat=3):
        for t2 in (lo, 1.0, hi):
            assert loop.radius(m * np.array(s), t2) < 1.0


def test_a_law_warns_of_its_box_and_still_flies():
    p = run_parameters("paper_harsh", law="hybrid")
    with pytest.warns(ProjectionWarning, match=r"law hybrid: .*corner Theta1 = \[\+1, \+1, \+1\], Theta2 = 0\.5"):
        law = Law(p, *nominal_model(p))
    assert not law.box.stable
    with warnings.catch_warnings():
        warnings.simplefilter("error", ProjectionWarning)
        for scenario, name in (("paper_realistic", "hybrid"), ("paper_harsh", "nominal")):
            q = run_parameters(scenario, law=name)
            Law(q, *nominal_model(q))
        make_controller(p, *nominal_model(p))  # the controller alone (the controller node) does not check


def test_hfv_analyze_reports_the_worst_corner(capsys):
    assert cli.main(["--scenario", "paper_realistic", "--law", "hybrid", "--domain", "discrete"]) == 0
    out = capsys.readouterr().out
    assert "projection box of hybrid (|Theta1_i| <= [0.02, 0.002, 0.004], Theta2 in [0.8, 1.25]):" \
           " frozen-stable at every corner; worst corner" in out
    assert cli.main(["--scenario", "paper_harsh", "--law", "adaptive", "--domain", "discrete", "--json", "-"]) == 0
    box = json.loads(capsys.readouterr().out)["adaptive"]["discrete"]["projection_box"]
    assert box["stable"] is False and box["worst_theta1"][2] == 1.0 and box["worst_radius"] > 1.0
    assert cli.main(["--scenario", "paper_harsh", "--law", "nominal", "--domain", "discrete"]) == 0
    assert "projection box" not in capsys.readouterr().out
