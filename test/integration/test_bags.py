"""Bags: round trip in both storages, independent MCAP reading, scoring, replay, crash safety."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from hfv_control.io.bag import BagError, read_bag, score_bag
from hfv_control.sim.scenarios import run_parameters
from hfv_control.sim.offline import simulate

REPO = Path(__file__).resolve().parents[2]
BIN = Path(sys.executable).parent
REFERENCE_BAG = REPO / "bags" / "reference" / "paper_harsh-hybrid-2s"
# the tests of ``recorded``'s two flights: under pytest-xdist on one worker (they fly once)
pytestmark = pytest.mark.xdist_group("bags")


def short(duration=1.0, law="hybrid", **sets):
    return run_parameters("paper_harsh", law=law, sets={"duration_s": duration, **sets})


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """One short hybrid run recorded in each storage (a domain of its own)."""
    from hfv_control.ros import runner
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    out = {}
    base = tmp_path_factory.mktemp("bags")
    p = short()
    for storage in ("mcap", "sqlite3"):
        path = base / storage
        run = runner.run_in_process(p, bag=str(path), storage=storage, timeout_s=120)
        out[storage] = (path, run)
    return p, out


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_round_trip_equals_the_live_run(recorded, storage):
    p, runs = recorded
    path, run = runs[storage]
    b = read_bag(path)
    n = len(run.t)
    assert b.counts["hfv/state"] == n and b.counts["hfv/elevator_cmd"] == n
    np.testing.assert_array_equal(b.x, run.x)
    np.testing.assert_array_equal(b.u, run.u)
    np.testing.assert_array_equal(b.dhat, run.dhat)
    np.testing.assert_array_equal(b.d, run.d)
    # and the live run is the offline core's
    np.testing.assert_allclose(run.x, simulate(p).x, atol=1e-9, rtol=0)
    meta = (path / "metadata.yaml").read_text()
    assert "offered_qos_profiles" in meta and ("mcap" if storage == "mcap" else "sqlite3") in meta


def test_mcap_read_independently_gives_the_same_messages_and_stamps(recorded):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    path, run = recorded[1]["mcap"]
    files = list(path.glob("*.mcap"))
    assert len(files) == 1
    states = {}
    with open(files[0], "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _schema, channel, message, ros in reader.iter_decoded_messages():
            if channel.topic == "/hfv/state":
                stamp = ros.header.stamp.sec * 10 ** 9 + ros.header.stamp.nanosec
                assert message.log_time == stamp  # log time is the simulation stamp
                states[stamp] = (ros.vector.x, ros.vector.y, ros.vector.z)
    h_ns = 1_000_000
    x = np.array([states[k * h_ns] for k in range(len(run.t))])
    np.testing.assert_array_equal(x, run.x)


def test_scorer_numbers_equal_the_live_runs(recorded):
    for storage in ("mcap", "sqlite3"):
        path, run = recorded[1][storage]
        live = run.score()
        scored = score_bag(path)
        assert scored["channels"] == live["channels"]
        assert scored["summary"] == live["summary"]


def test_replay_into_a_fresh_observer_reproduces_the_estimate(recorded, ros_context):
    import rclpy
    from geometry_msgs.msg import Vector3Stamped

    from hfv_control.ros import observer_node
    from hfv_control.ros.player import replay
    from hfv_control import topics as T
    from hfv_ros.messages import qos
    from hfv_control.ros.runner import node_parameters

    p, runs = recorded
    path, run = runs["mcap"]
    obs = observer_node.ObserverNode(context=ros_context,
                                     parameter_overrides=node_parameters(observer_node.SPECS, p))
    listener = rclpy.create_node("listener", context=ros_context)
    got = {}
    listener.create_subscription(Vector3Stamped, "hfv/disturbance_estimate",
                                 lambda m: got.__setitem__(T.stamp_ns(m.header.stamp),
                                                           (m.vector.x, m.vector.y, m.vector.z)), qos(T.LOOP_SUB))
    n = replay(str(path), rate=None, topics=["hfv/state", "hfv/elevator_cmd"], context=ros_context,
               extra_nodes=[obs, listener])
    assert n == 2 * len(run.t)
    est = np.array([got[k * 1_000_000] for k in range(len(run.t))])
    np.testing.assert_allclose(est, run.dhat, atol=1e-9, rtol=0)


def test_same_seed_twice_gives_identical_message_data(tmp_path, ros_domain):
    from rosbags.rosbag2 import Reader

    from hfv_control.ros import runner
    p = short(0.5)
    data = []
    for i in range(2):
        path = tmp_path / f"run{i}"
        runner.run_in_process(p, bag=str(path), timeout_s=60)
        with Reader(path) as r:
            data.append(sorted((c.topic, t, bytes(raw)) for c, t, raw in r.messages()))
    assert len(data[0]) > 0 and data[0] == data[1]


def _interrupt(tmp_path, storage, sig):
    bag = tmp_path / f"{storage}-{sig.name}"
    proc = subprocess.Popen([str(BIN / "hfv-sim"), "--ros", "--bag", str(bag), "--storage", storage,
                             "--duration", "30"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            env=dict(os.environ))
    deadline = time.monotonic() + 60
    # wait until the flight is well under way (the bag has data), then interrupt
    while time.monotonic() < deadline and proc.poll() is None:
        files = list(bag.glob("*.mcap")) + list(bag.glob("*.db3"))
        if files and files[0].stat().st_size > 200_000:
            break
        time.sleep(0.2)
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=60)
    return bag, proc.returncode, err.decode()


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_interrupted_run_leaves_a_readable_bag(tmp_path, ros_domain, storage, sig):
    bag, rc, err = _interrupt(tmp_path, storage, sig)
    assert rc == 130, err
    assert "closed and readable" in err and "Traceback" not in err
    b = read_bag(bag)
    k = b.counts["hfv/state"]
    assert 0 < k < 30001
    # every step up to the interruption is there, in order, and equals the offline core
    assert not np.isnan(b.x).any()
    np.testing.assert_allclose(b.x, simulate(short(30.0)).x[:k], atol=1e-9, rtol=0)


def test_sigkill_leaves_the_data_and_the_scorer_says_so(tmp_path, ros_domain):
    """What SIGKILL leaves (docs/reliability.md): the MCAP data written so far, no metadata.yaml (so
    neither the run description): the scorer refuses it in one line, and salvage writes a whole bag
    of every message the stream reader finds in it, still without the run description."""
    from mcap.stream_reader import StreamReader
    from mcap.records import Message

    bag, _, _ = _interrupt(tmp_path, "mcap", signal.SIGKILL)
    assert not (bag / "metadata.yaml").exists()
    n = 0
    with open(next(bag.glob("*.mcap")), "rb") as f:
        try:
            for rec in StreamReader(f).records:
                n += isinstance(rec, Message)
        except Exception:  # noqa: BLE001 - the file ends mid-record: expected
            pass
    assert n > 0
    r = subprocess.run([str(BIN / "hfv-score"), str(bag)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "metadata.yaml" in r.stderr
    r = subprocess.run([str(BIN / "hfv-score"), "--salvage", str(bag), str(tmp_path / "salvaged")],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 1 and r.stdout.startswith(f"hfv-score: wrote {tmp_path / 'salvaged'}: {n} messages of")
    assert "no run description" in r.stderr


def test_reference_bag_scores_as_the_core_computes():
    """The committed reference bag: a change in the numbers is noticed."""
    scored = score_bag(REFERENCE_BAG)
    info = read_bag(REFERENCE_BAG).info
    p = run_parameters(info["scenario"], sets=info["parameters"])
    fresh = simulate(p).score()
    for ch in ("theta", "alpha", "q", "mu"):
        for key in ("settled", "ts_s", "ov_pct"):
            assert scored["channels"][ch][key] == pytest.approx(fresh["channels"][ch][key], abs=1e-12)
        assert scored["channels"][ch]["ess"] == pytest.approx(fresh["channels"][ch]["ess"], abs=1e-12)
    np.testing.assert_allclose(read_bag(REFERENCE_BAG).x, simulate(p).x, atol=1e-9, rtol=0)


def test_a_replay_that_cannot_keep_the_rate_says_so(ros_domain):
    """The reference bag's 2 s (12,007 messages) at 1000x: no machine publishes 6 million messages a
    second, and hfv-replay says at what rate it played instead of implying the one asked."""
    from hfv_control.ros.player import load_messages

    r = subprocess.run([str(BIN / "hfv-replay"), str(REFERENCE_BAG), "--rate", "1000"], capture_output=True,
                       text=True, timeout=120)  # ros_domain: this test's own domain, exported
    assert r.returncode == 0 and f"published {len(load_messages(str(REFERENCE_BAG)))} messages" in r.stdout, r.stderr
    assert "warning: 2.0 s of the bag took" in r.stderr and "instead of the --rate 1000 asked" in r.stderr


def test_scorer_bad_inputs_one_line_each_and_others_still_scored(tmp_path):
    truncated = tmp_path / "truncated"
    truncated.mkdir()
    for f in REFERENCE_BAG.iterdir():
        data = f.read_bytes()
        (truncated / f.name).write_bytes(data[: len(data) // 2] if f.suffix == ".mcap" else data)
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "metadata.yaml").write_text("")
    noise = tmp_path / "noise"
    noise.mkdir()
    (noise / "metadata.yaml").write_bytes(os.urandom(512))
    (noise / "noise.mcap").write_bytes(os.urandom(4096))
    plain = tmp_path / "plain.txt"
    plain.write_text("not a bag")
    bad = [tmp_path / "missing", empty, noise, plain]
    r = subprocess.run([str(BIN / "hfv-score"), *map(str, bad), str(truncated), str(REFERENCE_BAG)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == len(bad) and all(line.startswith("hfv-score: error: ") for line in lines)
    assert "Traceback" not in r.stderr
    assert "paper_harsh" in r.stdout  # the good bag was still scored
    # half the MCAP: read up to its last whole message, an incomplete flight
    assert ("incomplete: truncated: 52 bytes after the last whole record; no end-of-flight report; ends at"
            " t = 1.13 s of 2 s") in r.stdout


def test_score_bag_rejects_a_missing_path(tmp_path):
    with pytest.raises(BagError, match="no such file"):
        read_bag(tmp_path / "nope")


def test_a_bag_records_the_measured_and_the_true_state_and_scores_the_truth(tmp_path, ros_domain):
    from hfv_control.ros import runner
    p = short(1.0, **{"sensor.noise_std": [0.0, 0.0, 2e-3]})
    bag = tmp_path / "noisy"
    run = runner.run_in_process(p, bag=str(bag), timeout_s=120)
    b = read_bag(bag)
    np.testing.assert_array_equal(b.x, run.x)
    np.testing.assert_array_equal(b.x_meas, run.x_meas)
    assert not np.array_equal(b.x, b.x_meas)
    scored = score_bag(bag)
    assert scored["scored_on"] == "hfv/state_true"
    assert scored["channels"] == run.score()["channels"]
