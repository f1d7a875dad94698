"""Bad input to ``hfv-replay`` and ``hfv-sim``: one clear line and status 2 before anything starts;
and ``hfv-score --format csv`` carries the labels its table gives (parameters not all known)."""
from __future__ import annotations

import csv
import io
import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from hfv_control.io.bag import RUN_KEY, score_bag
from hfv_control.ros.player import load_messages
from hfv_control.tools import score

REPO = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
REFERENCE_BAG = REPO / "bags" / "reference" / "paper_harsh-hybrid-2s"


def run(tool, *argv, timeout=120):
    return subprocess.run([str(BIN / tool), *map(str, argv)], capture_output=True, text=True, timeout=timeout)


def last_line(err):
    assert "Traceback" not in err, err
    return err.strip("\n").split("\n")[-1]


# --- hfv-replay ---------------------------------------------------------------------------------

@pytest.mark.parametrize("topic,why", [("/nonexistent", "not in the bag"), ("/hfv/done", "not replayed")])
def test_replay_a_topic_the_bag_cannot_replay_is_named_with_the_bag_topics(ros_domain, topic, why):
    r = run("hfv-replay", REFERENCE_BAG, "--topics", "/hfv/state", topic, "--as-fast-as-possible")
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip("\n").split("\n")
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    line = lines[0]
    assert line.startswith(f"hfv-replay: error: {REFERENCE_BAG}: topic {topic}: {why}"), line
    assert "unreadable" not in line and "/hfv/state" in line and "/hfv/outputs" in line
    assert r.stdout == ""
    # the topics it has still load, and only those
    assert {t.name for _, t, _ in load_messages(str(REFERENCE_BAG), ["/hfv/state"])} == {"hfv/state"}


@pytest.mark.parametrize("rate", ["nan", "inf"])
def test_replay_rate_must_be_finite_and_positive(ros_domain, rate):
    r = run("hfv-replay", REFERENCE_BAG, f"--rate={rate}", timeout=60)
    assert r.returncode == 2, r.stderr
    assert last_line(r.stderr) == (f"hfv-replay: error: --rate must be a finite number > 0, got {float(rate)}"
                                   " (see hfv-replay --help)")
    assert "published" not in r.stdout


# --- hfv-sim --ros --timeout ---------------------------------------------------------------------

@pytest.mark.parametrize("timeout", ["-1", "0", "nan"])
def test_sim_timeout_must_be_finite_and_positive_before_any_node_starts(ros_domain, timeout):
    r = run("hfv-sim", "--ros", f"--timeout={timeout}", "--duration", "0.2", timeout=60)
    assert r.returncode == 2, r.stderr
    assert last_line(r.stderr) == (f"hfv-sim: error: --timeout must be a finite number > 0, got {float(timeout)}"
                                   " (see hfv-sim --help)")
    assert "[plant]" not in r.stderr and r.stdout == ""  # no node ran



def test_a_ros_flight_the_plant_ended_writes_its_json_without_metrics(ros_domain, tmp_path):
    """hybrid at 50 Hz departs (test_cli's diverging run): through the nodes the plant refuses its
    command of 2.84 rad at 0.12 s (past +-pi/2; offline flies it, and departs at 0.16 s) and holds the
    last good one, and theta departs at 0.24 s; the plant ends the flight there, diverged. hfv-sim
    says so in one line, exits 1, and its --json holds the status, the reason and the steps flown,
    and no metric (before, no file at all)."""
    out = tmp_path / "ended.json"
    r = run("hfv-sim", "--ros", "--set", "control_rate_hz=50", "--duration", "1", "--json", out, timeout=120)
    assert r.returncode == 1, r.stderr
    assert last_line(r.stderr).startswith("hfv-sim: error: the plant ended the run: diverged: theta departed at"
                                          " t = 0.240 s"), r.stderr
    res = json.loads(out.read_text())
    assert (res["status"], res["complete"], res["law"], res["rate_hz"]) == ("diverged", False, "hybrid", 50.0)
    # 11 steps flown (states 0..11, t = 0.22 s); the 12th took theta past 1 rad from its command
    assert (res["steps"], res["planned_steps"], res["ends_at_s"]) == (11, 50, pytest.approx(0.22))
    assert res["reason"].startswith("theta departed at t = 0.240 s")
    assert "channels" not in res and "summary" not in res and "realtime" not in res  # lockstep: no realtime figures
    assert res["retunes"] == []


def test_a_ros_flight_the_plant_ended_and_a_json_it_cannot_write_keeps_both_reasons(ros_domain, tmp_path):
    r = run("hfv-sim", "--ros", "--set", "control_rate_hz=50", "--duration", "1", "--json", tmp_path / "no" / "x.json",
            timeout=120)
    assert r.returncode == 1, r.stderr  # the flight's failure, not bad input (2)
    line = last_line(r.stderr)
    assert line.startswith("hfv-sim: error: the plant ended the run: diverged: theta departed at t = 0.240 s"), line
    assert line.endswith(f"; cannot write {tmp_path / 'no' / 'x.json'}: No such file or directory"), line


# --- hfv-score --format csv ----------------------------------------------------------------------

def edited_bag(tmp_path: Path, name: str, edit) -> Path:
    """A copy of the reference bag whose run description ``edit`` changed (as a reviewer did)."""
    bag = tmp_path / name
    shutil.copytree(REFERENCE_BAG, bag)
    meta_file = bag / "metadata.yaml"
    meta = yaml.safe_load(meta_file.read_text())
    custom = meta["rosbag2_bagfile_information"]["custom_data"]
    info = json.loads(custom[RUN_KEY])
    edit(info)
    custom[RUN_KEY] = json.dumps(info, sort_keys=True)
    meta_file.write_text(yaml.safe_dump(meta))
    return bag


def no_observer(info):
    del info["nodes"]["/observer"]
    info["missing_nodes"] = ["/observer"]


def differing(info):
    info["disagreements"] = {"vehicle.mass_kg": {"/controller": 9000.0, "/plant": 9295.44}}


def csv_rows(capsys, *bags):
    rc = score.main([*map(str, bags), "--format", "csv"])
    out, err = capsys.readouterr()
    return rc, list(csv.DictReader(io.StringIO(out)))


def test_score_csv_labels_a_bag_whose_parameters_are_not_all_known(capsys, tmp_path):
    missing, differ = edited_bag(tmp_path, "missing", no_observer), edited_bag(tmp_path, "differ", differing)
    rc, rows = csv_rows(capsys, missing, differ, REFERENCE_BAG)
    assert rc == 1  # as with the table
    by_bag = {}
    for row in rows:
        by_bag.setdefault(row["bag"], []).append(row)
    assert all(len(v) == 4 for v in by_bag.values()) and len(by_bag) == 3
    for row in by_bag[str(missing)]:
        assert row["parameters_known"] == "False" and row["missing_nodes"] == "/observer"
        assert row["disagreements"] == "" and row["retunes"] == ""
    for row in by_bag[str(differ)]:
        assert row["parameters_known"] == "False" and row["missing_nodes"] == ""
        assert json.loads(row["disagreements"]) == {"vehicle.mass_kg": {"/controller": 9000.0, "/plant": 9295.44}}
    for row in by_bag[str(REFERENCE_BAG)]:
        assert row["parameters_known"] == "True" and row["missing_nodes"] == row["disagreements"] == ""
    # the table says the same of the same bags
    assert score.main([str(missing), str(REFERENCE_BAG)]) == 1
    assert capsys.readouterr()[0].count("hybrid (parameters?)") == 1


def test_score_csv_carries_the_retunes(capsys):
    r = score_bag(REFERENCE_BAG)
    r["retunes"] = [{"t_s": 0.5, "node": "/controller", "parameter": "cascade.w_theta", "old": 2.0, "new": 3.0}]
    rows = list(csv.DictReader(io.StringIO(score.as_csv([r]))))
    assert rows and all(json.loads(row["retunes"]) == r["retunes"] for row in rows)
    assert all(row["parameters_known"] == "True" for row in rows)  # a retune leaves them known


# --- hfv-analyze --adaptation final of a flight that diverged -----------------------------------

def test_analyze_final_adaptation_of_a_departed_flight_is_labelled_or_refused(tmp_path):
    """At 120 Hz the hybrid flight goes non-finite: its final Theta is no loop (a LinAlgError
    traceback before; now one line, status 1). With a 100x disturbance it departs with a finite,
    projected Theta: the margins are printed with a note that the flight diverged (before, as if
    the adaptation had converged)."""
    r = run("hfv-analyze", "--scenario", "paper_harsh", "--law", "hybrid", "--adaptation", "final",
            "--set", "control_rate_hz=120")
    assert r.returncode == 1 and r.stdout == "", r.stderr
    assert "diverged" in last_line(r.stderr) and "not finite" in last_line(r.stderr)
    r = run("hfv-analyze", "--scenario", "paper_harsh", "--law", "hybrid", "--adaptation", "final",
            "--set", "disturbance_scale=100", "--json", tmp_path / "m.json")
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip().split("\n")[-1].startswith("note: hybrid: the offline flight diverged"), r.stdout
    margins = json.loads((tmp_path / "m.json").read_text())["hybrid"]
    assert all(m["adaptation_note"].startswith("hybrid: the offline flight diverged") for m in margins.values())


# --- the paper's rows, and summaries that cannot mislead -------------------------------------------

def sim_out(capsys, *argv):
    from hfv_control.tools.sim import main
    assert main(["--offline", *argv]) == 0
    return capsys.readouterr().out


def test_the_papers_row_goes_only_beside_the_scenario_as_configured(capsys, tmp_path):
    """With the disturbance off, hybrid "beat" the paper by four orders of magnitude beside its
    row; a changed parameter makes another flight: the row is withheld, the note names it, and the
    JSON says what was changed (nothing for the scenario as configured, whatever the seed)."""
    out = sim_out(capsys, "--set", "disturbance_scale=0", "--set", "elevator_delay_steps=3",
                  "--json", str(tmp_path / "a.json"))
    assert "  paper  " not in out
    assert "not beside flights with disturbance_scale, elevator_delay_steps changed" in out
    assert json.loads((tmp_path / "a.json").read_text())["changed_from_scenario"] == [
        "disturbance_scale", "elevator_delay_steps"]
    out = sim_out(capsys, "--seed", "3", "--json", str(tmp_path / "b.json"))
    assert "  paper  " in out and "changed)" not in out
    assert json.loads((tmp_path / "b.json").read_text())["changed_from_scenario"] == []


def test_a_summary_with_no_step_says_so_or_that_the_flight_diverged(capsys):
    """theta_c = 0 leaves no scored channel with a step: the summary read "not settled" even for a
    flight whose every channel diverged (1 Hz)."""
    out = sim_out(capsys, "--set", "theta_c_deg=0", "--set", "control_rate_hz=1")
    assert re.search(r"paper_harsh\s+hybrid\s+ours\s+diverged\s", out), out
    out = sim_out(capsys, "--set", "theta_c_deg=0", "--duration", "5")
    assert re.search(r"paper_harsh\s+hybrid\s+ours\s+no step\s", out), out


def test_a_flight_no_longer_than_the_window_is_said_to_be_unable_to_settle(capsys):
    out = sim_out(capsys, "--duration", "2")
    assert "theta    not settled" in out
    assert "(a 2 s flight cannot settle with a 2 s steady-state window, metrics.ess_window_s" in out
    assert "cannot settle" not in sim_out(capsys, "--duration", "2", "--set", "metrics.ess_window_s=1")


def test_a_recording_larger_than_the_memory_is_refused_before_it_is_made(capsys, monkeypatch):
    """duration_s = 1e6 is in range, and its 1e9 recorded steps got the process killed; the need
    is computed from the records' size (21 doubles a step, twice for what is derived from them)
    and set against the memory available, here pretended to be 1 GiB."""
    from hfv_control.sim import flight
    from hfv_control.tools.sim import main
    monkeypatch.setattr(flight, "available_memory", lambda: 2 ** 30)
    steps = 4_000_001  # 4000 s at 1 kHz: 1.25 GiB, with what is derived from it
    assert main(["--offline", "--duration", "4000"]) == 2
    line = last_line(capsys.readouterr().err)
    # 4,000,001 steps x 21 doubles x 8 B x 2 = 1,344,000,336 B = 1.25 GiB
    assert line == (f"hfv-sim: error: recording 1 run(s) of {steps} steps needs about"
                    f" 1.3 GiB, more than the 1.0 GiB available: fly a shorter"
                    f" duration_s or a lower control_rate_hz (a campaign, hfv-montecarlo, records nothing per step)")
    monkeypatch.setattr(flight, "available_memory", lambda: None)  # unknown: nothing refused
    assert main(["--offline", "--duration", "0.5"]) == 0


def test_a_retuned_flight_gets_no_paper_row_and_unknown_parameters_none_either():
    """A bag's flight retuned mid-air (hfv-score) is not the scenario's flight, whatever its start
    parameters; a result whose parameters could not be compared (None) gets no row either."""
    from hfv_control.io.report import comparison_table
    from hfv_control.sim.offline import simulate
    from hfv_control.sim.scenarios import run_parameters
    from hfv_control.tools.sim import result_dict
    r = result_dict(simulate(run_parameters("paper_harsh", law="hybrid")))
    assert "  paper  " in comparison_table([r])
    retuned = {**r, "retunes": [{"t_s": 5.0, "node": "/controller", "parameter": "cascade.w_theta", "old": 2.0,
                                 "new": 3.0}]}
    text = comparison_table([retuned])
    assert "  paper  " not in text and "not beside flights with cascade.w_theta changed" in text
    text = comparison_table([{**r, "changed_from_scenario": None}])
    assert "  paper  " not in text and "could not be compared with the scenario's)" in text
