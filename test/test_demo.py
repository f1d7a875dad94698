"""hfv-demo: the comparison offline and through the nodes, several runs at once."""
from __future__ import annotations

import re

import pytest

from hfv_control.tools import demo
from hfv_control.io.bag import score_bag
from hfv_control.sim.scenarios import run_parameters
from hfv_control.sim.offline import simulate


def test_offline_demo_prints_the_core_numbers(capsys):
    assert demo.main(["--offline", "--scenarios", "paper_harsh", "--laws", "hybrid,nominal"]) == 0
    out = capsys.readouterr().out
    assert "2 runs in" in out and "Hybrid, paper_harsh, all channels:" in out
    th = simulate(run_parameters("paper_harsh", law="hybrid")).score()["channels"]["theta"]
    assert re.search(rf"paper_harsh\s+hybrid\s+theta: ts {th['ts_s']:.2f} s\s+ess {th['ess']:.2e} rad", out)
    # the scorecard follows: the nominal law's delay margins (continuous, discrete) and the largest
    # settling delay, as hfv-analyze and the bisection give them (test_delay_margin.py checks those;
    # docs/analysis.md derives the margins by hand: 0.4298, 10.89 rad/s, 55.88 deg, 89.54 ms)
    card = out.split("Scorecard")[1]
    assert re.search(r"nominal\s+0\.43\.\.inf\s+55\.9@10\.9\s+89\.54\s+0\.43\.\.192\s+55\.6@10\.9\s+89\.04\s+87\.00",
                     card), card
    # paper_realistic's row of indi_observer: seed 0's theta from the core, and the share of seeds
    # 0..99 that settle, flown one by one here
    th = simulate(run_parameters("paper_realistic", law="indi_observer")).score()["channels"]["theta"]
    share = sum(simulate(run_parameters("paper_realistic", law="indi_observer", sets={"seed": s})).score()
                ["channels"]["theta"]["settled"] is True for s in range(100))
    assert re.search(rf"indi_observer\s+not settled\s+{th['ess']:.2e}\s+{th['ov_pct']:.2f}\s+{share} %",
                     card), card


@pytest.mark.parametrize("args, message", [(["--laws", "hybrid,pid"], "unknown pid"),
                                           (["--scenarios", "paper_hard"], "unknown paper_hard"),
                                           (["--duration", "-1"], "'duration_s' = -1.0 is invalid"),
                                           (["--jobs", "0"], "--jobs 0: need at least 1")])
def test_demo_refuses_bad_arguments_before_flying(capsys, tmp_path, args, message):
    with pytest.raises(SystemExit) as e:
        demo.main(["--bags", str(tmp_path)] + args)
    assert e.value.code == 2
    assert message in capsys.readouterr().err
    assert not any(tmp_path.iterdir()), "nothing recorded"


def test_parallel_demo_through_the_nodes_scores_each_bag_like_the_core(tmp_path, capsys, ros_domain):
    """Two runs at once, each worker on its own ROS domain: neither sees the other's topics
    (a crossed message would change the numbers, which equal the offline core's)."""
    import signal
    handlers = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    rc = demo.main(["--bags", str(tmp_path), "--scenarios", "paper_harsh", "--laws", "hybrid,nominal",
                    "--duration", "2", "--jobs", "2", "--no-scorecard"])
    assert rc == 0
    assert {sig: signal.getsignal(sig) for sig in handlers} == handlers, "signal handlers given back"
    out = capsys.readouterr().out
    assert "2 runs in" in out and "2 at a time" in out
    (run_dir,) = [d for d in tmp_path.iterdir() if d.is_dir()]
    for law in ("hybrid", "nominal"):
        bag = run_dir / f"paper_harsh-{law}"
        assert (run_dir / f"paper_harsh-{law}.png").stat().st_size > 10_000
        ref = simulate(run_parameters("paper_harsh", law=law, sets={"duration_s": 2.0})).score()
        assert score_bag(bag)["channels"] == ref["channels"]


def test_ctrl_c_stops_a_parallel_demo_with_every_bag_readable(tmp_path, ros_domain):
    """SIGINT to the whole process group (a terminal's Ctrl-C): exit 130 within seconds, no worker
    left behind, no next run started, and every bag begun is closed and scores."""
    import os
    import signal
    import subprocess
    import sys
    import time
    from pathlib import Path

    exe = Path(sys.executable).parent / "hfv-demo"
    proc = subprocess.Popen([str(exe), "--bags", str(tmp_path), "--scenarios", "paper_harsh",
                             "--laws", "hybrid,nominal,adaptive", "--duration", "60", "--jobs", "2", "--no-scorecard"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline and len([f for f in tmp_path.glob("*/*/*.mcap")
                                               if f.stat().st_size > 100_000]) < 2:
        time.sleep(0.2)
    os.killpg(proc.pid, signal.SIGINT)
    t0 = time.monotonic()
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err.decode()[-2000:]
    assert time.monotonic() - t0 < 20
    assert "interrupted: 0 of 3 runs done" in err.decode()
    deadline = time.monotonic() + 15  # multiprocessing's resource tracker leaves last
    while (left := subprocess.run(["pgrep", "-g", str(proc.pid)], capture_output=True, text=True).stdout.split()) \
            and time.monotonic() < deadline:
        time.sleep(0.2)
    assert left == [], f"processes left behind: {left}"
    bags = sorted(d.name for d in tmp_path.glob("*/*") if d.is_dir())
    assert bags == ["paper_harsh-hybrid", "paper_harsh-nominal"], bags  # the third never started
    for d in tmp_path.glob("*/*"):
        if d.is_dir():
            assert score_bag(d)["channels"]["theta"]["step"] > 0  # closed (metadata.yaml) and readable
