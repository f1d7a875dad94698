"""hfv-demo: the comparison offline and through the nodes, several runs at once."""
from __future__ import annotations

import re

import pytest

from hfv_control import demo
from hfv_control.bag import score_bag
from hfv_control.config import run_parameters
from hfv_control.simulator import simulate


def test_offline_demo_prints_the_core_numbers(capsys):
    assert demo.main(["--offline", "--scenarios", "paper_harsh", "--laws", "hybrid,nominal"]) == 0
    out = capsys.readouterr().out
    assert "2 runs in" in out and "Hybrid, paper_harsh, all channels:" in out
    th = simulate(run_parameters("paper_harsh", law="hybrid")).score()["channels"]["theta"]
    assert re.search(rf"paper_harsh\s+hybrid\s+theta: ts {th['ts_s']:.2f} s\s+ess {th['ess']:.2e} rad", out)


def test_demo_refuses_unknown_names(capsys):
    with pytest.raises(SystemExit) as e:
        demo.main(["--offline", "--laws", "hybrid,pid"])
    assert e.value.code == 2
    assert "unknown pid" in capsys.readouterr().err


def test_parallel_demo_through_the_nodes_scores_each_bag_like_the_core(tmp_path, capsys, ros_domain):
    """Two runs at once, each worker on its own ROS domain: neither sees the other's topics
    (a crossed message would change the numbers, which equal the offline core's)."""
    rc = demo.main(["--bags", str(tmp_path), "--scenarios", "paper_harsh", "--laws", "hybrid,nominal",
                    "--duration", "2", "--jobs", "2"])
    assert rc == 0
    out = capsys.readouterr().out
    assert "2 runs in" in out and "2 at a time" in out
    (run_dir,) = [d for d in tmp_path.iterdir() if d.is_dir()]
    for law in ("hybrid", "nominal"):
        bag = run_dir / f"paper_harsh-{law}"
        assert (run_dir / f"paper_harsh-{law}.png").stat().st_size > 10_000
        ref = simulate(run_parameters("paper_harsh", law=law, sets={"duration_s": 2.0})).score()
        assert score_bag(bag)["channels"] == ref["channels"]
