"""``hfv-sim`` command line."""
import csv
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import brentq

from hfv_control.tools import sim as cli
from hfv_control.tools.sim import main
from hfv_control.sim.scenarios import run_parameters
from hfv_control.sim.offline import simulate

HFV_SIM = Path(sys.executable).parent / "hfv-sim"
CHANNEL_KEYS = {"settled", "ts_s", "ess", "ov_pct"}


def strict_json(text):
    """json.loads that refuses NaN / Infinity (not JSON per RFC 8259)."""
    def refuse(c):
        raise ValueError(f"non-standard JSON constant {c}")
    return json.loads(text, parse_constant=refuse)


def run_json(capsys, *argv):
    rc = main(["--offline", *argv, "--json", "-"])
    out, err = capsys.readouterr()
    assert rc == 0, err
    return strict_json(out)


def cascade_ts(wt, wq=20.0):
    """2 % settling time of theta for wq wt / ((s + wt)(s + wq)) (analysis)."""
    return brentq(lambda t: (wq * math.exp(-wt * t) - wt * math.exp(-wq * t)) / (wq - wt) - 0.02, 0.01, 100.0)


def test_json_layout(capsys):
    res = run_json(capsys, "--scenario", "paper_ideal", "--law", "nominal", "--duration", "6", "--seed", "3")
    assert {"scenario", "law", "seed", "iy_ratio", "duration_s", "rate_hz", "channels", "summary"} <= set(res)
    assert res["scenario"] == "paper_ideal" and res["law"] == "nominal" and res["seed"] == 3
    assert res["duration_s"] == 6.0 and res["rate_hz"] == 1000.0
    assert res["iy_ratio"] == 1.0  # delta_iy = 0 in the ideal scenario
    assert set(res["channels"]) == {"theta", "alpha", "q", "mu"}
    for ch in res["channels"].values():
        assert CHANNEL_KEYS <= set(ch)
    th = res["channels"]["theta"]
    assert th["settled"] is True
    assert th["ts_s"] == pytest.approx(cascade_ts(2.0), abs=5e-3)
    assert res["channels"]["q"]["settled"] is None and res["channels"]["q"]["ts_s"] is None
    assert res["summary"]["channels"] == ["theta"] and res["summary"]["ts_max_s"] == th["ts_s"]


def test_json_ts_null_when_not_settled(capsys):
    res = run_json(capsys, "--scenario", "paper_ideal", "--law", "paper_literal", "--duration", "1")
    th = res["channels"]["theta"]
    assert th["settled"] is False and th["ts_s"] is None
    assert th["ess"] == pytest.approx(math.radians(3.27))  # theta never leaves 0
    assert res["summary"]["all_settled"] is False and res["summary"]["ts_max_s"] is None


def test_json_harsh_seed_and_iy_ratio(capsys):
    res = run_json(capsys, "--scenario", "paper_harsh", "--law", "nominal", "--seed", "5", "--duration", "0.5")
    r = np.random.default_rng(5).random()
    # the inertia draw of docs/design.md section 1.4, paper_harsh's delta_iy = 0.2
    assert res["iy_ratio"] == pytest.approx(1 + 0.2 * (2 * r - 1), rel=1e-12)


def test_set_changes_the_result(capsys):
    base = run_json(capsys, "--scenario", "paper_ideal", "--law", "nominal", "--duration", "6")
    fast = run_json(capsys, "--scenario", "paper_ideal", "--law", "nominal", "--duration", "6",
                    "--set", "cascade.w_theta=4")
    ts0, ts1 = base["channels"]["theta"]["ts_s"], fast["channels"]["theta"]["ts_s"]
    assert ts0 == pytest.approx(cascade_ts(2.0), abs=5e-3)
    assert ts1 == pytest.approx(cascade_ts(4.0), abs=5e-3)
    assert ts1 < 0.6 * ts0  # the outer loop's pole -w_theta dominates: doubled, ts about halves


def main_text(monkeypatch, argv):
    """main() printing its text report (to the current, captured sys.stdout)."""
    return main(argv)


def test_json_to_file_also_prints_the_report(capsys, monkeypatch, tmp_path):
    out = tmp_path / "r.json"
    rc = main_text(monkeypatch, ["--scenario", "paper_harsh", "--law", "hybrid", "--duration", "1",
                                 "--json", str(out)])
    stdout, _ = capsys.readouterr()
    assert rc == 0
    res = strict_json(out.read_text())
    assert res["law"] == "hybrid" and res["scenario"] == "paper_harsh"
    assert "theta" in stdout and "5.28" not in stdout  # a 1 s flight: no paper row beside it, and why
    assert "the paper's rows go beside 20 s flights, as the paper's; not beside these of 1 s" in stdout
    rc = main_text(monkeypatch, ["--scenario", "paper_harsh", "--law", "hybrid"])
    stdout, _ = capsys.readouterr()
    assert rc == 0 and "5.28" in stdout  # the paper's Table 3 hybrid ts,max beside ours, 20 s


@pytest.mark.parametrize("sets", [[], ["--set", "model.actuator=custom", "--set", "elevator_delay_steps=7"]],
                         ids=["departed", "non-finite"])
def test_a_departed_flight_reads_diverged_with_its_numbers_short(capsys, monkeypatch, sets):
    """paper_realistic's hybrid flight flown as the paper prints the law (unhedged, no leakage, the
    box |Theta1_i| <= 1) departs; paper_ideal's hybrid with
    7 periods of delay its model does not know goes non-finite. Each channel's ts cell reads
    'diverged' exactly when the core's ess is above 1 rad or missing, and no cell prints 17 digits;
    the demo's progress line prints the same flights (it once formatted a missing ess)."""
    from hfv_control.tools.demo import _line

    scenario = "paper_ideal" if sets else "paper_realistic"
    printed = [] if sets else ["--set", "adaptive.hedging=false", "--set", "adaptive.sigma=0",
                               "--set", "adaptive.theta1_max=1", "--set", "adaptive.theta2_min=0.5",
                               "--set", "adaptive.theta2_max=2"]
    argv = ["--scenario", scenario, "--law", "hybrid", *sets, *printed]
    assert main_text(monkeypatch, argv) == 0
    out, _ = capsys.readouterr()
    score = simulate(cli.parameters_from_args(cli.build_parser().parse_args(argv))).score()
    rows = {line.split()[0]: line for line in out.splitlines()[3:7]}
    for ch, m in score["channels"].items():
        assert (rows[ch].split()[1] == "diverged") == (m["ess"] is None or m["ess"] > 1.0), rows[ch]
    assert any(m["ess"] is None or m["ess"] > 1.0 for m in score["channels"].values())
    assert all(len(cell) < 12 for line in rows.values() for cell in line.split())
    line = _line(0, 1, scenario, "hybrid", score, 0.1)
    ess = score["channels"]["theta"]["ess"]
    assert "ts diverged" in line and f"ess {'-' if ess is None else format(ess, '.2e')} rad" in line


def test_text_report_without_paper_row(capsys, monkeypatch):
    rc = main_text(monkeypatch, ["--scenario", "paper_ideal", "--law", "nominal", "--duration", "0.5"])
    out, _ = capsys.readouterr()
    assert rc == 0
    assert "paper has no row" in out
    assert "not settled" in out  # 0.5 s is too short to settle


def test_text_report_follows_sys_stdout():
    import contextlib
    import io
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = main(["--scenario", "paper_ideal", "--law", "nominal", "--duration", "0.1"])
    assert rc == 0
    assert "paper_ideal" in buf.getvalue()


def test_csv(tmp_path, capsys):
    path = tmp_path / "run.csv"
    rc = main(["--scenario", "paper_harsh", "--law", "hybrid", "--duration", "0.5", "--csv", str(path)])
    capsys.readouterr()
    assert rc == 0
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    assert rows[0] == ["t", "alpha", "q", "theta", "u", "dhat1", "dhat2", "dhat3", "theta2", "u_applied"]
    data = np.array(rows[1:], dtype=float)
    assert data.shape == (501, 10)  # N + 1 rows for N = 500 steps
    np.testing.assert_allclose(data[:, 0], np.arange(501) * 1e-3, rtol=0, atol=1e-15)
    run = simulate(run_parameters("paper_harsh", law="hybrid", sets={"duration_s": 0.5}))
    np.testing.assert_array_equal(data[:, 1:4], run.x)          # lossless repr()
    np.testing.assert_array_equal(data[:, 4], run.u)
    np.testing.assert_array_equal(data[:, 5:8], run.dhat)
    np.testing.assert_array_equal(data[:, 8], run.theta2)
    np.testing.assert_array_equal(data[:-1, 9], run.u[:-1])  # no limits: the command is flown
    assert np.isnan(data[-1, 9])  # the last command is never flown
    assert np.ptp(data[:, 3]) > 1e-4 and np.ptp(data[:, 6]) > 1e-3


def one_line(err):
    lines = err.strip("\n").split("\n")
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


BAD = [
    (["--law", "pid"], "law"),
    (["--scenario", "paper_nice"], "paper_nice"),
    (["--set", "cascade.w_phi=3"], "cascade.w_phi"),
    (["--set", "cascade.w_theta=fast"], "cascade.w_theta"),
    (["--set", "observer.eps=0"], "observer.eps"),
    (["--set", "vehicle.mass_kg=0"], "vehicle.mass_kg"),
    (["--set", "vehicle.mass_kg=-5"], "vehicle.mass_kg"),
    (["--set", "delta_mu_deg=5.5"], "delta_mu_deg"),
    (["--set", "delta_mu_deg=-6"], "delta_mu_deg"),
    (["--set", "delta_iy=0.95"], "delta_iy"),
    (["--set", "observer.phi=[1, 2]"], "observer.phi"),
    (["--set", "observer.form=literal"], "observer.form"),
    (["--set", "seed=1.5"], "seed"),
    (["--seed", "abc"], "seed"),
    (["--duration", "0"], "duration_s"),
    (["--set", "cascade.w_theta"], "cascade.w_theta"),
    (["--law", "paper_literal", "--set", "adaptive.p_source=lyapunov"], "Hurwitz"),
    # in range, but no law can be built: no elevator authority (a traceback before)
    (["--set", "aero.cm_de=0"], "elevator pitch authority"),
    (["--law", "indi", "--set", "aero.cm_de=0"], "elevator pitch authority"),
]


@pytest.mark.parametrize("argv,name", BAD, ids=[" ".join(a) for a, _ in BAD])
def test_bad_input_exits_2_with_one_line(capsys, argv, name):
    rc = main(["--offline", "--scenario", "paper_harsh", "--duration", "0.1", *argv])
    out, err = capsys.readouterr()
    assert rc == 2
    line = one_line(err)
    assert name in line
    assert line.startswith("hfv-sim: error:")


def test_bad_values_name_value_and_range(capsys):
    main(["--set", "delta_iy=0.95", "--duration", "0.1"])
    line = one_line(capsys.readouterr()[1])
    assert "'delta_iy'" in line and "0.95" in line and ">= 0 and <= 0.9" in line
    main(["--set", "observer.eps=0", "--duration", "0.1"])
    line = one_line(capsys.readouterr()[1])
    assert "'observer.eps'" in line and "0.0" in line and "> 0" in line
    assert main(["--set", "iy_ratio=0.05", "--duration", "0.1"]) == 2  # in the descriptor's 0..10, not usable
    line = one_line(capsys.readouterr()[1])
    assert "iy_ratio 0.05" in line and "0 (drawn from seed) or 0.1 to 10" in line


@pytest.mark.parametrize("text", ["/**:\n  ros__parameters:\n    seed: [1, 2\n", "/**:\n  params:\n    seed: 1\n"])
def test_malformed_params_file(capsys, tmp_path, text):
    f = tmp_path / "my_params.yaml"
    f.write_text(text)
    rc = main(["--params-file", str(f), "--duration", "0.1"])
    assert rc == 2
    assert "my_params.yaml" in one_line(capsys.readouterr()[1])


def test_params_file_is_applied(capsys, tmp_path):
    f = tmp_path / "fast.yaml"
    f.write_text("/**:\n  ros__parameters:\n    cascade:\n      w_theta: 4.0\n")
    res = run_json(capsys, "--scenario", "paper_ideal", "--law", "nominal", "--duration", "6",
                   "--params-file", str(f))
    assert res["channels"]["theta"]["ts_s"] == pytest.approx(cascade_ts(4.0), abs=5e-3)


def test_unwritable_output(capsys, tmp_path):
    rc = main(["--duration", "0.1", "--csv", str(tmp_path / "missing_dir" / "x.csv")])
    assert rc == 2
    assert "x.csv" in one_line(capsys.readouterr()[1])


def test_huge_number_is_a_clean_error(capsys):
    rc = main(["--duration", "0.1", "--set", "cascade.w_theta=1" + "0" * 400])
    assert rc == 2


def test_exponent_notation_is_accepted(capsys):
    rc = main(["--duration", "0.1", "--set", "observer.eps=1e-3"])
    assert rc == 0, capsys.readouterr()[1]


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
def test_diverging_run_still_writes_valid_json(capsys):
    rc = main(["--scenario", "paper_harsh", "--law", "hybrid", "--set", "control_rate_hz=50", "--json", "-"])
    out, _ = capsys.readouterr()
    assert rc == 0
    res = json.loads(out)  # the run itself is reported as diverged/not settled ...
    assert res["channels"]["theta"]["settled"] is False
    strict_json(out)       # ... but the file must be standard JSON


def subprocess_env():
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    return env


def test_console_script():
    assert HFV_SIM.exists(), HFV_SIM
    p = subprocess.run([str(HFV_SIM), "--offline", "--scenario", "paper_ideal", "--law", "hybrid",
                        "--duration", "5", "--json", "-"],
                       capture_output=True, text=True, timeout=120, env=subprocess_env())
    assert p.returncode == 0, p.stderr
    res = strict_json(p.stdout)
    assert res["law"] == "hybrid" and res["channels"]["theta"]["settled"] is True
    assert res["channels"]["theta"]["ts_s"] <= 2.1  # the nominal closed loop's 2 % time, 2.0087 s (cascade_ts)
    p = subprocess.run([str(HFV_SIM), "--set", "vehicle.mass_kg=0"], capture_output=True, text=True,
                       timeout=120, env=subprocess_env())
    assert p.returncode == 2
    assert "vehicle.mass_kg" in one_line(p.stderr)
    assert p.stdout == ""


def test_a_closed_pipe_ends_the_tool_quietly():
    """``hfv-sim ... | head -1``: the reader gone before the report, the tool ends with status 1 and
    no BrokenPipeError traceback (the read end is closed before the tool has even imported)."""
    # nominal: the default law's projection box draws a warning (docs/analysis.md), not this test's business
    p = subprocess.Popen([str(HFV_SIM), "--scenario", "paper_ideal", "--law", "nominal",
                          "--duration", "0.1"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    p.stdout.close()
    _, err = p.communicate(timeout=120)
    assert p.returncode == 1 and err == "", err


def test_the_ov_columns_of_ours_and_the_papers_rows_have_one_format():
    """2 decimals, and 2 significant digits where 2 decimals would show 0.00..0.09: the paper's
    18.18 (once 18.2 beside a 30.56), 0.005, 0.03 and 0.001 as it gives them, ours alike."""
    from hfv_control.io.report import comparison_table, fmt_ov
    from hfv_control.tools.sim import result_dict
    results = [result_dict(simulate(run_parameters(s, law=law)))
               for s, law in (("paper_harsh", "nominal"), ("paper_harsh", "adaptive"), ("paper_harsh", "hybrid"),
                              ("paper_ideal", "hybrid"))]
    rows = comparison_table(results).splitlines()[2:]
    # the paper's ov,max and ov,min as its Tables 3 and 4 print them; ours, docs/design.md section 4's
    # 22.8 / 21.2 / 0.98 / 0 % (theta is the only scored channel: max = min)
    assert [row.split()[-2:] for row in rows if "paper" in row.split()] == [
        ["30.56", "18.18"], ["13.89", "0.005"], ["7.50", "0.03"], ["3.96", "0.001"]]
    assert [row.split()[-2:] for row in rows if "ours" in row.split()] == [
        ["22.75", "22.75"], ["21.22", "21.22"], ["0.98", "0.98"], ["0.00", "0.00"]]
    assert [fmt_ov(v) for v in (0.0456, 0.0949, 0.0996, 0.1, 5e-05, 4.78e16, None)] == [
        "0.046", "0.095", "0.10", "0.10", "5e-05", "4.78e+16", "-"]
