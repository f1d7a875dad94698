"""Every tool refuses bad input in one line on stderr, ``<tool>: error: ...``, and exit status 2
(the README's promise): argparse's errors too, each with the hint to ``--help`` instead of its
usage lines, and a mistyped law, scenario, parameter or choice with the nearest one."""
from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

from hfv_control.tools import analyze, demo, montecarlo, param, replay, score, sim

REPO = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
BAG = str(REPO / "bags" / "reference" / "paper_harsh-hybrid-2s")
MAINS = {"hfv-sim": sim.main, "hfv-score": score.main, "hfv-replay": replay.main, "hfv-analyze": analyze.main,
         "hfv-montecarlo": montecarlo.main, "hfv-demo": demo.main, "hfv-param": param.main}
LAWS = "nominal, adaptive, hybrid, paper_literal, indi, indi_observer"
SCENARIOS = "paper_harsh, paper_ideal, paper_command, paper_realistic"

#: (tool, argv, the line): {tmp} is the test's directory, {bag} a recorded flight. The first case
#: of each tool also runs as the user runs it (a process of its own).
CASES = [
    ("hfv-sim", ["--lwa", "hybrid"], "hfv-sim: error: unrecognized arguments: --lwa hybrid (see hfv-sim --help)"),
    ("hfv-sim", ["--bag", "x"], "hfv-sim: error: --multiprocess and --bag need --ros (see hfv-sim --help)"),
    ("hfv-sim", ["--offline", "--ros"],
     "hfv-sim: error: argument --ros: not allowed with argument --offline (see hfv-sim --help)"),
    ("hfv-sim", ["--storage", "mcp"], "hfv-sim: error: argument --storage: invalid choice: 'mcp' (choose from 'mcap',"
                                      " 'sqlite3') (did you mean 'mcap'?) (see hfv-sim --help)"),
    ("hfv-sim", ["--timeout", "x"],
     "hfv-sim: error: argument --timeout: invalid float value: 'x' (see hfv-sim --help)"),
    ("hfv-sim", ["--ros", "--timeout", "0"],
     "hfv-sim: error: --timeout must be a finite number > 0, got 0.0 (see hfv-sim --help)"),
    ("hfv-sim", ["--law", "hybird"], "hfv-sim: error: parameter 'law' = 'hybird' is invalid (unknown value): allowed"
                                     f" one of {LAWS} (did you mean 'hybrid'?)"),
    ("hfv-sim", ["--set", "law=hybird"], "hfv-sim: error: parameter 'law' = 'hybird' is invalid (unknown value):"
                                         f" allowed one of {LAWS} (did you mean 'hybrid'?)"),
    ("hfv-sim", ["--set", "cascade.w_thta=3"],
     "hfv-sim: error: unknown parameter 'cascade.w_thta' (did you mean 'cascade.w_theta'?)"),
    ("hfv-sim", ["--scenario", "paper_hars"],
     f"hfv-sim: error: unknown scenario 'paper_hars': allowed one of {SCENARIOS} (did you mean 'paper_harsh'?)"),
    ("hfv-sim", ["--params-file", "{tmp}/bad.yaml"],  # '}}': a } once filled in
     "hfv-sim: error: params file {tmp}/bad.yaml: not valid YAML at the end, after line 3 (expected ',' or '}}', but"
     " got '<stream end>')"),
    ("hfv-score", [], "hfv-score: error: the following arguments are required: BAG (see hfv-score --help)"),
    ("hfv-score", ["--format", "tabel", "{bag}"], "hfv-score: error: argument --format: invalid choice: 'tabel'"
                                                  " (choose from 'table', 'markdown', 'csv') (did you mean 'table'?)"
                                                  " (see hfv-score --help)"),
    ("hfv-score", ["{tmp}/none"], "hfv-score: error: {tmp}/none: no such file or directory"),
    ("hfv-replay", ["{bag}", "--rate", "0"],
     "hfv-replay: error: --rate must be a finite number > 0, got 0.0 (see hfv-replay --help)"),
    ("hfv-replay", ["{bag}", "--rate", "x"],
     "hfv-replay: error: argument --rate: invalid float value: 'x' (see hfv-replay --help)"),
    ("hfv-replay", ["{bag}", "--rates", "2"],  # once ignored (argparse's unknown arguments taken for ROS's)
     "hfv-replay: error: unrecognized arguments: --rates 2 (see hfv-replay --help)"),
    ("hfv-replay", ["{bag}", "--rate", "2", "--as-fast-as-possible"],
     "hfv-replay: error: argument --as-fast-as-possible: not allowed with argument --rate (see hfv-replay --help)"),
    ("hfv-replay", [], "hfv-replay: error: the following arguments are required: bag (see hfv-replay --help)"),
    ("hfv-analyze", ["--law", "hybird"],
     f"hfv-analyze: error: --law hybird: allowed one of {LAWS}, or all (did you mean 'hybrid'?)"),
    ("hfv-analyze", ["--domain", "discret"], "hfv-analyze: error: argument --domain: invalid choice: 'discret'"
                                             " (choose from 'continuous', 'discrete', 'both') (did you mean"
                                             " 'discrete'?) (see hfv-analyze --help)"),
    ("hfv-analyze", ["--scorecard", "--law", "hybrid"],
     "hfv-analyze: error: --scorecard takes only --json (its scenarios, laws and domains are fixed)"
     " (see hfv-analyze --help)"),
    ("hfv-analyze", ["--set", "cascade.w_thta=3"],
     "hfv-analyze: error: unknown parameter 'cascade.w_thta' (did you mean 'cascade.w_theta'?)"),
    ("hfv-montecarlo", ["--laws", "nominal,hybird"],
     f"hfv-montecarlo: error: --laws: unknown law 'hybird': allowed one of {LAWS} (did you mean 'hybrid'?)"),
    ("hfv-montecarlo", ["--runs", "x"],
     "hfv-montecarlo: error: argument --runs: invalid int value: 'x' (see hfv-montecarlo --help)"),
    ("hfv-montecarlo", ["--runs", "0"], "hfv-montecarlo: error: --runs 0: allowed an integer >= 1"),
    ("hfv-montecarlo", ["--backend", "dsk"], "hfv-montecarlo: error: argument --backend: invalid choice: 'dsk'"
                                             " (choose from 'local', 'dask') (did you mean 'dask'?)"
                                             " (see hfv-montecarlo --help)"),
    ("hfv-montecarlo", ["--scheduler", "tcp://127.0.0.1:1"],
     "hfv-montecarlo: error: --scheduler needs --backend dask (see hfv-montecarlo --help)"),
    ("hfv-montecarlo", ["--scenario", "paper_hars"], "hfv-montecarlo: error: unknown scenario 'paper_hars':"
                                                     f" allowed one of {SCENARIOS} (did you mean 'paper_harsh'?)"),
    ("hfv-montecarlo", ["--vary", "delta_y"], "hfv-montecarlo: error: --vary: unknown variation 'delta_y': allowed"
                                              " delta_iy, delta_mu_deg, disturbance_phase, disturbance_scale,"
                                              " elevator_delay_steps, elevator_bandwidth_rad_s, sensor_noise or none"
                                              " (did you mean 'delta_iy'?)"),
    ("hfv-demo", ["--bags", "{tmp}", "--laws", "hybird"], f"hfv-demo: error: --laws: unknown hybird; expected some of"
                                                          f" {LAWS} (did you mean 'hybrid'?) (see hfv-demo --help)"),
    ("hfv-demo", ["--bags", "{tmp}", "--scenarios", "paper_hars"],
     f"hfv-demo: error: --scenarios: unknown paper_hars; expected some of {SCENARIOS} (did you mean 'paper_harsh'?)"
     " (see hfv-demo --help)"),
    ("hfv-demo", ["--bags", "{tmp}", "--jobs", "0"],
     "hfv-demo: error: --jobs 0: need at least 1 (see hfv-demo --help)"),
    ("hfv-demo", ["--storage", "mcp"], "hfv-demo: error: argument --storage: invalid choice: 'mcp' (choose from"
                                       " 'mcap', 'sqlite3') (did you mean 'mcap'?) (see hfv-demo --help)"),
    ("hfv-param", ["set"], "hfv-param: error: the following arguments are required: node_name, parameter_name, value"
                           " (see hfv-param set --help)"),
    ("hfv-param", ["sett", "/controller", "cascade.w_theta", "3"],
     "hfv-param: error: argument COMMAND: invalid choice: 'sett' (choose from 'list', 'get', 'set', 'describe',"
     " 'dump', 'load') (did you mean 'set'?) (see hfv-param --help)"),
    ("hfv-param", [], "hfv-param: error: the following arguments are required: COMMAND (see hfv-param --help)"),
    ("hfv-param", ["get", "/controller", "cascade.w_theta", "--timeout", "x"],
     "hfv-param: error: argument --timeout: invalid int value: 'x' (see hfv-param get --help)"),
    ("hfv-param", ["list", "--bogus"], "hfv-param: error: unrecognized arguments: --bogus (see hfv-param --help)"),
]
FIRST = {}
for _case in CASES:
    FIRST.setdefault(_case[0], _case)


def ids(cases):
    return [" ".join([tool, *argv]) for tool, argv, _ in cases]


@pytest.fixture
def fill(tmp_path):
    """``{tmp}`` and ``{bag}`` in a case's text, with a parameter file whose YAML ends unfinished."""
    (tmp_path / "bad.yaml").write_text("/**:\n  ros__parameters:\n    cascade: {w_theta: 3\n")
    return lambda text: text.format(tmp=tmp_path, bag=BAG)


def test_every_tool_is_tested():
    setup = (REPO / "setup.py").read_text()
    assert set(re.findall(r'"(hfv-[a-z]+) = hfv_control\.tools\.', setup)) == set(MAINS) == set(FIRST)


@pytest.mark.parametrize("tool,argv,line", CASES, ids=ids(CASES))
def test_bad_input_is_one_line_and_exit_2(capsys, fill, tool, argv, line):
    try:
        rc = MAINS[tool]([fill(a) for a in argv])
    except SystemExit as e:  # argparse's refusals end the process
        rc = e.code
    out, err = capsys.readouterr()
    assert (rc, err, out) == (2, fill(line) + "\n", "")


@pytest.mark.parametrize("tool,argv,line", FIRST.values(), ids=ids(FIRST.values()))
def test_the_user_sees_one_line_and_exit_2(fill, tool, argv, line):
    r = subprocess.run([str(BIN / tool), *map(fill, argv)], capture_output=True, text=True, timeout=60)
    assert (r.returncode, r.stderr, r.stdout) == (2, fill(line) + "\n", "")


def test_help_is_still_the_whole_usage(capsys):
    with pytest.raises(SystemExit) as e:
        sim.main(["--help"])
    out, err = capsys.readouterr()
    assert e.value.code == 0 and err == ""
    assert out.startswith("usage: hfv-sim [-h] [--offline | --ros]") and "--set NAME=VALUE" in out
    assert len(out.splitlines()) > 20
