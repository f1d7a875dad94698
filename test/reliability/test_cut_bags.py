"""Bags cut short (a crash, a full disk, a copy cut off): an MCAP is read up to its last whole
record and scored as incomplete, never with a message that was not recorded; ``hfv-score
--salvage`` writes a whole bag of it; a sqlite3 storage cut short is refused (rosbags opens none)."""
from __future__ import annotations

import shutil
import struct
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings, strategies as st

from hfv_control.io.bag import BagError, BagWriter, open_storage, read_bag, score_bag
from hfv_control.tools import score as score_tool

REPO = Path(__file__).resolve().parents[2]
REFERENCE_BAG = REPO / "bags" / "reference" / "paper_harsh-hybrid-2s"
MCAP = REFERENCE_BAG / "paper_harsh-hybrid-2s.mcap"
STEPPED = ("x", "x_meas", "u", "d", "dhat", "adaptation", "y")


@pytest.fixture(scope="module")
def whole():
    with open_storage(REFERENCE_BAG) as s:
        messages = [(t.topic, stamp, bytes(raw)) for t, stamp, raw in s.messages()]
    return read_bag(REFERENCE_BAG), messages


def cut_copy(dst: Path, keep: int, *, metadata: bool = True, source: Path = REFERENCE_BAG) -> Path:
    """A copy of ``source`` whose storage file keeps its first ``keep`` bytes."""
    dst.mkdir()
    for f in source.iterdir():
        if f.name == "metadata.yaml":
            if metadata:
                shutil.copy(f, dst)
        else:
            (dst / f.name).write_bytes(f.read_bytes()[:keep])
    return dst


@pytest.fixture
def score(capsys):
    """``hfv-score ARGS`` (its main, in this process: a second interpreter per call would cost a
    second): returncode, stdout, stderr."""
    def run(*args: str) -> SimpleNamespace:
        capsys.readouterr()
        rc = score_tool.main(list(args))
        out, err = capsys.readouterr()
        return SimpleNamespace(returncode=rc, stdout=out, stderr=err)
    return run


# 20 cut points, drawn afresh each run (each reads a cut copy of the 2 s flight: ~0.5 s), and the three below
@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(keep=st.integers(0, MCAP.stat().st_size))
@example(keep=0).via("an empty file")
@example(keep=30).via("inside the header record")
@example(keep=MCAP.stat().st_size).via("the whole file")
def test_an_mcap_cut_anywhere_holds_only_what_was_recorded(whole, tmp_path_factory, keep):
    full, full_messages = whole
    bag = cut_copy(tmp_path_factory.mktemp("cut") / "bag", keep)
    if keep == 0:
        with pytest.raises(BagError, match=r"unreadable bag \(ReaderError: File .* seems to be empty\.\)$"):
            read_bag(bag)
        return
    with open_storage(bag) as s:
        messages = [(t.topic, stamp, bytes(raw)) for t, stamp, raw in s.messages()]
    # the messages of the file's first bytes, each one as recorded
    assert len(messages) <= len(full_messages) and set(messages) <= set(full_messages)
    if not any(topic == "/hfv/state" for topic, _, _ in messages):  # cut before the first state
        with pytest.raises(BagError) as e:
            read_bag(bag)
        assert str(e.value) == f"{bag}: no hfv/state messages ({s.damage})" and s.damage.startswith("truncated: ")
        return
    f = read_bag(bag)
    res = f.completeness()
    if keep == MCAP.stat().st_size:
        assert res["complete"] and res["damage"] is None and len(messages) == len(full_messages)
        return
    assert res["complete"] is False and res["damage"].startswith("truncated: ")
    assert res["ends_at_s"] <= full.completeness()["ends_at_s"]
    n = len(f.t)
    for name in STEPPED:
        got, ref = getattr(f, name), getattr(full, name)[:n]
        there = ~np.isnan(got)
        assert np.array_equal(got[there], ref[there]), name  # every step read is the flight's own
    assert f.done in (None, full.done) and f.commands == full.commands[:len(f.commands)]


def test_the_last_1000_bytes_cut_lose_no_message_and_salvage_gives_the_flight_back(whole, tmp_path, score):
    """The issue's case: 1000 bytes off the end are the summary's (chunk indexes, statistics, the
    footer); every message is there, the bag scores as incomplete, the salvaged one as the original."""
    full, full_messages = whole
    bag = cut_copy(tmp_path / "cut", MCAP.stat().st_size - 1000)
    r = score(str(bag))
    assert r.returncode == 1 and r.stderr == ""
    assert "incomplete: truncated: 1312 bytes after the last whole record" in r.stdout
    res = score_bag(bag)
    assert (res["complete"], res["ends_at_s"], res["damage"]) == (
        False, 2.0, "truncated: 1312 bytes after the last whole record")
    assert res["channels"]["theta"]["ess"] is None  # withheld, as for any incomplete flight
    r = score("--salvage", str(bag), str(tmp_path / "salvaged"))
    assert r.returncode == 0 and r.stdout == (
        f"hfv-score: wrote {tmp_path / 'salvaged'}: 12008 messages of {bag}, t = 0.000 to 2.000 s (truncated: 1312"
        " bytes after the last whole record)\n")
    salvaged, reference = score_bag(tmp_path / "salvaged"), score_bag(REFERENCE_BAG)
    assert salvaged["complete"] and salvaged["channels"] == reference["channels"]
    assert salvaged["salvaged"] == {"from": str(bag), "damage": "truncated: 1312 bytes after the last whole record",
                                    "messages": 12008}
    with open_storage(tmp_path / "salvaged") as s:
        assert [(t.topic, stamp, bytes(raw)) for t, stamp, raw in s.messages()] == full_messages
    assert (tmp_path / "salvaged" / "metadata.yaml").read_text().count("ros_distro: jazzy") == 1


def test_a_cut_in_a_chunk_keeps_its_whole_messages_and_salvage_writes_them(whole, tmp_path, score):
    full, full_messages = whole
    bag = cut_copy(tmp_path / "cut", 600_000)  # inside the first chunk (bytes 43 to 1,048,900)
    res = score_bag(bag)
    assert (res["complete"], res["status"], res["damage"]) == (
        False, None, "truncated: 182 bytes after the last whole record")
    assert res["ends_at_s"] == pytest.approx(0.724, abs=1e-12) and res["gaps"] == []
    r = score(str(bag))
    assert r.returncode == 1 and ("incomplete: truncated: 182 bytes after the last whole record; no end-of-flight"
                                  " report; ends at t = 0.72 s of 2 s") in r.stdout
    assert score("--salvage", str(bag), str(tmp_path / "salvaged")).returncode == 0
    f = read_bag(tmp_path / "salvaged")
    assert f.damage is None and f.completeness()["ends_at_s"] == res["ends_at_s"]
    np.testing.assert_array_equal(f.x, full.x[:len(f.t)])
    with open_storage(tmp_path / "salvaged") as s:
        got = [(t.topic, stamp, bytes(raw)) for t, stamp, raw in s.messages()]
    assert len(got) == 4351 and set(got) <= set(full_messages)
    r = score("--salvage", str(bag), str(tmp_path / "salvaged"))  # never over a bag
    assert r.returncode == 2 and r.stderr == (f"hfv-score: error: {tmp_path / 'salvaged'} already exists: a bag is"
                                              " never overwritten\n")


def test_a_summary_less_mcap_reads_whole_and_one_without_footer_as_cut(tmp_path):
    """A writer that left no summary (a footer whose summary offset is 0) wrote a whole file; one
    that stopped after the data section wrote no footer: every message is there, the bag is not."""
    data = MCAP.read_bytes()
    at = 8
    while data[at] != 0x0F:  # to the end of the DataEnd record, the data section's last
        at += 9 + struct.unpack_from("<Q", data, at + 1)[0]
    at += 9 + struct.unpack_from("<Q", data, at + 1)[0]
    footer = b"\x02" + struct.pack("<QQQI", 20, 0, 0, 0) + b"\x89MCAP0\r\n"
    for name, body in (("no-summary", data[:at] + footer), ("no-footer", data[:at])):
        (tmp_path / name).mkdir()
        shutil.copy(REFERENCE_BAG / "metadata.yaml", tmp_path / name)
        (tmp_path / name / MCAP.name).write_bytes(body)
    reference = score_bag(REFERENCE_BAG)
    assert score_bag(tmp_path / "no-summary") == {**reference, "bag": str(tmp_path / "no-summary")}
    res = score_bag(tmp_path / "no-footer")
    assert (res["complete"], res["status"], res["ends_at_s"], res["damage"]) == (
        False, "completed", 2.0, "truncated: no footer after the last whole record")


def test_a_bag_without_metadata_is_refused_and_salvaged_without_parameters(whole, tmp_path, score):
    full, full_messages = whole
    bag = cut_copy(tmp_path / "killed", MCAP.stat().st_size - 1000, metadata=False)
    r = score(str(bag))
    assert r.returncode == 2 and r.stdout == "" and r.stderr == (
        f"hfv-score: error: {bag}: no metadata.yaml (a recorder killed before it closed the bag leaves none), so no"
        " run description: the flight's parameters are unknown and it cannot be scored; `hfv-score --salvage"
        f" {bag} OUT` still writes what its MCAP holds into a whole bag, without them\n")
    out = tmp_path / "salvaged"
    r = score("--salvage", str(bag), str(out))
    assert r.returncode == 1 and r.stderr == (
        f"hfv-score: warning: {bag} had no metadata.yaml, so {out} has no run description either: the flight's"
        " parameters are unknown and it cannot be scored (ros2 bag, Foxglove and PlotJuggler read it)\n")
    with open_storage(out) as s, open_storage(REFERENCE_BAG) as ref:
        assert [(t.topic, stamp, bytes(raw)) for t, stamp, raw in s.messages()] == full_messages
        # the topics as the MCAP's channels recorded them, QoS included
        assert sorted(s.topics, key=lambda t: t.topic) == sorted(
            (t._replace(counted=n) for t in ref.topics for n in [sum(m[0] == t.topic for m in full_messages)]
             if n), key=lambda t: t.topic)
    r = score(str(out))
    assert r.returncode == 2 and r.stderr == (
        f"hfv-score: error: {out}: no run description (hfv_control.run in metadata.yaml): the flight's parameters"
        " are unknown, so it cannot be scored\n")


def test_a_folder_with_a_killed_bag_reports_it(tmp_path, score):
    """``hfv-score DIR``: a bag a killed recorder left (no metadata.yaml) is not passed over."""
    shutil.copytree(REFERENCE_BAG, tmp_path / "runs" / "a-whole")
    cut_copy(tmp_path / "runs" / "b-killed", 1_200_000, metadata=False)
    r = score(str(tmp_path / "runs"))
    assert r.returncode == 2 and "a-whole" in r.stdout
    assert r.stderr.startswith(f"hfv-score: error: {tmp_path / 'runs' / 'b-killed'}: no metadata.yaml")


@pytest.fixture(scope="module")
def sqlite_bag(tmp_path_factory):
    """The reference flight in a sqlite3 storage (the messages and metadata copied as recorded)."""
    path = tmp_path_factory.mktemp("sqlite") / "bag"
    with open_storage(REFERENCE_BAG) as s, BagWriter(path, storage="sqlite3") as w:
        for topic, stamp, raw in s.messages():
            w.copy(topic, stamp, raw)
        for key, text in s.custom.items():
            w.set_custom(key, text)
    return path


@pytest.mark.parametrize("missing", [1, 4096, 10_000, 600_000, None])
def test_a_sqlite3_storage_cut_short_is_refused_in_one_line(sqlite_bag, tmp_path, score, missing):
    """rosbags opens a sqlite3 database only with every page there (and sqlite would read a cut
    page's missing bytes as zeros): refused, exit 2, whatever the cut."""
    db = next(sqlite_bag.glob("*.db3"))
    size = db.stat().st_size
    keep = 50 if missing is None else size - missing  # None: not even sqlite's header is whole
    bag = cut_copy(tmp_path / "cut", keep, source=sqlite_bag)
    r = score(str(bag))
    assert r.returncode == 2 and r.stdout == "" and len(r.stderr.splitlines()) == 1
    if missing is None:
        assert r.stderr.startswith(f"hfv-score: error: {bag}: unreadable bag (ReaderError: ")
    else:
        assert r.stderr == (f"hfv-score: error: {bag}: the sqlite3 storage is cut short ({missing} of its {size}"
                            " bytes missing): rosbags opens no sqlite3 database with pages missing, so nothing of"
                            " it can be read or salvaged\n")
    assert score("--salvage", str(bag), str(tmp_path / "out")).returncode == 2 and not (tmp_path / "out").exists()


def test_the_whole_sqlite3_copy_reads_as_the_reference(sqlite_bag, whole):
    f = read_bag(sqlite_bag)
    assert f.damage is None and f.completeness()["complete"] and f.counts == whole[0].counts
    np.testing.assert_array_equal(f.x, whole[0].x)


def test_the_player_refuses_a_cut_bag_and_names_salvage(tmp_path):
    from hfv_control.ros.player import load_messages
    bag = cut_copy(tmp_path / "cut", 600_000)
    with pytest.raises(BagError) as e:
        load_messages(str(bag))
    assert str(e.value) == (f"{bag}: truncated: 182 bytes after the last whole record: hfv-replay plays whole bags;"
                            f" `hfv-score --salvage {bag} OUT` writes one of what it holds")
