"""Damaged bags given to the scorer and the player: one clear line each, exit status 2,
and the scorer still scores the good bags of the same call; but an MCAP cut short, which the
scorer reads up to its last whole record as an incomplete flight (test_cut_bags.py)."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parents[2]
BIN = Path(sys.executable).parent
REFERENCE_BAG = REPO / "bags" / "reference" / "paper_harsh-hybrid-2s"


def damaged(tmp_path: Path) -> dict[str, Path]:
    out = {}
    trunc = tmp_path / "truncated"
    trunc.mkdir()
    for f in REFERENCE_BAG.iterdir():
        data = f.read_bytes()
        (trunc / f.name).write_bytes(data[: len(data) // 3] if f.suffix == ".mcap" else data)
    out["truncated"] = trunc
    zero = tmp_path / "zero-length"
    zero.mkdir()
    for f in REFERENCE_BAG.iterdir():
        (zero / f.name).write_bytes(b"" if f.suffix == ".mcap" else f.read_bytes())
    out["zero-length"] = zero
    noise = tmp_path / "random-bytes"
    noise.mkdir()
    for f in REFERENCE_BAG.iterdir():
        (noise / f.name).write_bytes(os.urandom(max(64, f.stat().st_size // 100)))
    out["random-bytes"] = noise
    wrong = tmp_path / "wrong-format"
    wrong.mkdir()
    for f in REFERENCE_BAG.iterdir():
        data = f.read_bytes()
        (wrong / (f.stem + ".db3" if f.suffix == ".mcap" else f.name)).write_bytes(data)
    out["wrong-format"] = wrong
    plain = tmp_path / "a-file.mcap"
    mcap = next(p.name for p in REFERENCE_BAG.iterdir() if p.suffix == ".mcap")
    plain.write_bytes((REFERENCE_BAG / mcap).read_bytes())
    out["a file, not a directory"] = plain
    out["missing"] = tmp_path / "missing"
    # the metadata of another recording (a reviewer paired a nominal run's with a hybrid storage):
    # its counts are not the storage's
    foreign = tmp_path / "foreign-metadata"
    shutil.copytree(REFERENCE_BAG, foreign)
    meta = yaml.safe_load((foreign / "metadata.yaml").read_text())
    for t in meta["rosbag2_bagfile_information"]["topics_with_message_count"]:
        if t["topic_metadata"]["name"] == "/hfv/state":
            t["message_count"] -= 1370
    (foreign / "metadata.yaml").write_text(yaml.safe_dump(meta))
    out["foreign-metadata"] = foreign
    return out


def test_scorer_one_line_per_damaged_bag_and_the_good_one_scored(tmp_path):
    bad = damaged(tmp_path)
    cut = bad.pop("truncated")
    r = subprocess.run([str(BIN / "hfv-score"), *map(str, bad.values()), str(cut), str(REFERENCE_BAG)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    # the third of the MCAP left is read up to its last whole message (0.75 s of the flight's 2 s)
    assert ("incomplete: truncated: 6 bytes after the last whole record; no end-of-flight report; ends at"
            " t = 0.75 s of 2 s") in r.stdout
    lines = r.stderr.strip().splitlines()
    assert len(lines) == len(bad), r.stderr
    for line, path in zip(lines, bad.values()):
        assert line.startswith(f"hfv-score: error: {path}")
    assert lines[list(bad).index("foreign-metadata")].endswith(
        "metadata.yaml counts 631 messages on /hfv/state, the storage holds 2001: the metadata is not this"
        " storage's; put back the metadata.yaml recorded with it (`ros2 bag reindex` would rebuild one"
        " without the run description, which scoring needs)")
    assert "Traceback" not in r.stderr
    assert "paper_harsh-hybrid-2s" in r.stdout and "hybrid" in r.stdout


@pytest.mark.parametrize("kind", ["truncated", "zero-length", "random-bytes", "wrong-format",
                                  "a file, not a directory", "missing", "foreign-metadata"])
def test_player_refuses_a_damaged_bag_in_one_line(tmp_path, kind, ros_domain):
    path = damaged(tmp_path)[kind]
    r = subprocess.run([str(BIN / "hfv-replay"), str(path), "--as-fast-as-possible"], capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("hfv-replay: error: ") and "Traceback" not in r.stderr
