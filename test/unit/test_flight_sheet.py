"""The flight sheet (hfv_control/io/plot.py; hfv-sim --plot, hfv-score --plot): units on every
axis, the adaptation in panels of its own for the laws that adapt only, retunes and law
switches marked at their times, read from the matplotlib objects."""
from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import numpy as np
import pytest

from hfv_control.core.base import LAWS
from hfv_control.io.bag import read_bag
from hfv_control.io.plot import Mark, figure
from hfv_control.sim.offline import simulate
from hfv_control.sim.scenarios import run_parameters
from hfv_control.tools import score
from hfv_control.tools.sim import run_series, write_plot

REFERENCE_BAG = Path(__file__).resolve().parents[2] / "bags" / "reference" / "paper_harsh-hybrid-2s"
#: A unit in parentheses closes every y label.
UNIT = re.compile(r"\((deg|deg/s|deg/s\^2|g|rad/s|rad/s\^2|rad per state unit|dimensionless)\)$")


def sheet(law: str, **kwargs):
    run = simulate(run_parameters("paper_harsh", law=law, sets={"duration_s": 2.0}))
    return figure(run_series(run), run.r, f"paper_harsh / {law}", **kwargs), run


def by_label(fig) -> dict:
    return {ax.get_ylabel(): ax for ax in fig.axes}


@pytest.mark.parametrize("law", ["nominal", "indi", "hybrid", "adaptive"])
def test_every_axis_has_its_unit_and_only_an_adaptive_law_gets_the_adaptation_panels(law):
    """The disturbances in their state's rate units (d1 rad/s, d2 rad/s^2, d3 rad/s), the
    estimate beside them only with an observer; Theta1 and Theta2 each in a panel of their own,
    with Theta1's components' units and no offset on Theta2's axis, for the adaptive laws only."""
    fig, run = sheet(law)
    spec = LAWS[law]
    axes = by_label(fig)
    assert all(UNIT.search(label) for label in axes), list(axes)
    assert {"alpha (deg)", "q (deg/s)", "theta (deg)", "elevator command (deg)"} <= set(axes)
    est = ", dhat{}" if spec.observer else ""
    d_labels = [f"d1{est.format(1)}, alpha's rate (rad/s)", f"d2{est.format(2)}, q's acceleration (rad/s^2)",
                f"d3{est.format(3)}, theta's rate (rad/s)"]
    for i, label in enumerate(d_labels):
        lines = axes[label].get_lines()
        np.testing.assert_array_equal(lines[0].get_ydata(), run.d[:, i])  # drawn in rad units, as the label says
        assert len(lines) == (2 if spec.observer else 1)
    theta_axes = [label for label in axes if label.startswith("Theta")]
    assert len(fig.axes) == (14 if spec.adaptive else 12)
    if not spec.adaptive:
        assert theta_axes == []
        return
    assert theta_axes == ["Theta1 (rad per state unit)", "Theta2 (dimensionless)"]
    t1, t2 = axes["Theta1 (rad per state unit)"], axes["Theta2 (dimensionless)"]
    assert [text.get_text() for text in t1.get_legend().get_texts()] == [
        "Theta1[alpha] (rad/rad)", "Theta1[q] (rad/(rad/s))", "Theta1[theta] (rad/rad)"]
    np.testing.assert_array_equal(t2.get_lines()[0].get_ydata(), run.theta2)
    fig.draw_without_rendering()
    assert t2.yaxis.get_offset_text().get_text() == ""  # Theta2's ticks read 1.0002, not '+1' and 0.0002
    assert t1.get_xlabel() == t2.get_xlabel() == "t (s)"


def test_retunes_and_law_switches_are_marked_at_their_times_on_every_panel():
    fig, _ = sheet("hybrid", marks=[(0.5, "cascade.w_theta 2.0 -> 3.0 (controller)"),
                                     Mark(1.25, "law hybrid -> nominal (controller, observer)", True)])
    expected = ["1: t = 0.500 s, retune: cascade.w_theta 2.0 -> 3.0 (controller)",
                "2: t = 1.250 s, law switch: law hybrid -> nominal (controller, observer)"]
    for ax in fig.axes:
        marks = {ln.get_label(): ln for ln in ax.get_lines() if ln.get_label() in expected}
        assert [marks[e].get_xdata()[0] for e in expected] == [0.5, 1.25]
        assert marks[expected[0]].get_color() != marks[expected[1]].get_color()
    key = [[t.get_text() for t in legend.get_texts()] for legend in fig.legends]
    assert expected in key
    tags = [(t.get_text(), t.xy[0]) for t in fig.axes[0].texts]
    assert tags == [("1", 0.5), ("2", 1.25)]


def test_a_bag_sheet_marks_its_retunes_once_a_change_and_shows_the_adaptation_of_a_law_switched_to(
        monkeypatch, tmp_path):
    """hfv-score --plot: the reference bag (hybrid, 2 s) with retunes set on it; a law switch
    announced by two nodes is one mark; a flight that started nominal and was switched to
    hybrid says so in its title and gets the estimate and the adaptation panels."""
    f = read_bag(REFERENCE_BAG)
    retunes = [{"t_s": 0.5, "node": "/controller", "parameter": "cascade.w_theta", "old": 2.0, "new": 3.0},
               {"t_s": 1.0, "node": "/controller", "parameter": "law", "old": "nominal", "new": "hybrid"},
               {"t_s": 1.0, "node": "/observer", "parameter": "law", "old": "nominal", "new": "hybrid"}]
    switched = dataclasses.replace(f, info={**f.info, "law": "nominal"}, retunes=retunes)
    monkeypatch.setattr(score, "read_bag", lambda path: switched)
    fig = score.plot_bag(REFERENCE_BAG, tmp_path / "sheet.png")
    assert (tmp_path / "sheet.png").read_bytes()[:4] == b"\x89PNG"
    assert [t.get_text() for t in fig.legends[1].get_texts()] == [
        "1: t = 0.500 s, retune: cascade.w_theta 2.0 -> 3.0 (controller)",
        "2: t = 1.000 s, law switch: law nominal -> hybrid (controller, observer)"]
    assert fig.legends[0].get_title().get_text() == "paper_harsh / nominal -> hybrid / seed 0"
    axes = by_label(fig)
    assert "Theta2 (dimensionless)" in axes and "d2, dhat2, q's acceleration (rad/s^2)" in axes
    monkeypatch.setattr(score, "read_bag", lambda path: dataclasses.replace(f, info={**f.info, "law": "nominal"}))
    assert not any(label.startswith("Theta") for label in by_label(score.plot_bag(REFERENCE_BAG, tmp_path / "n.png")))


def test_a_live_run_sheet_is_titled_by_the_laws_it_flew_and_marks_its_retunes(tmp_path):
    """hfv-sim --ros --plot: the retunes the nodes announced (hfv/applied: no old value, each node
    its own) are marked as hfv-score marks a bag's, the old value the one before; a run started
    nominal and switched to hybrid is titled so and gets the estimate and the adaptation."""
    run = simulate(run_parameters("paper_harsh", law="nominal", sets={"duration_s": 2.0}))
    run.retunes = [{"t_s": 0.5, "node": "/controller", "parameter": "cascade.w_theta", "new": 3.0},
                   {"t_s": 1.0, "node": "/controller", "parameter": "law", "new": "hybrid"},
                   {"t_s": 1.0, "node": "/observer", "parameter": "law", "new": "hybrid"},
                   {"t_s": 1.5, "node": "/controller", "parameter": "cascade.w_theta", "new": 4.0}]
    fig = write_plot(str(tmp_path / "sheet.png"), run)
    assert (tmp_path / "sheet.png").read_bytes()[:4] == b"\x89PNG"
    assert fig.legends[0].get_title().get_text() == "paper_harsh / nominal -> hybrid / seed 0"
    assert [t.get_text() for t in fig.legends[1].get_texts()] == [
        "1: t = 0.500 s, retune: cascade.w_theta 2.0 -> 3.0 (controller)",
        "2: t = 1.000 s, law switch: law nominal -> hybrid (controller, observer)",
        "3: t = 1.500 s, retune: cascade.w_theta 3.0 -> 4.0 (controller)"]
    axes = by_label(fig)
    assert "Theta2 (dimensionless)" in axes and "d2, dhat2, q's acceleration (rad/s^2)" in axes
    run.retunes = []
    assert not any(label.startswith("Theta") for label in by_label(write_plot(str(tmp_path / "n.png"), run)))
