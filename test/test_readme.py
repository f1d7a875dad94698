"""The documents say what the code does (the generated parts: test_docs_tables.py), and the README is
a front page."""
from pathlib import Path

from hfv_control.core.specs import SCHEMA
from hfv_control.core.specs import RECORDER_SPECS

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
PARAMETERS = ROOT / "docs" / "parameters.md"


def test_every_parameter_is_in_the_table():
    text = PARAMETERS.read_text(encoding="utf-8")
    missing = [s.name for s in (*SCHEMA, *RECORDER_SPECS) if f"`{s.name}`" not in text]
    assert missing == []


def test_readme_names_the_two_commands_first():
    text = README.read_text(encoding="utf-8")
    assert text.index("make demo") < text.index("## One run")
    assert text.index("make test") < text.index("## One run")


def test_the_ros_install_pins_what_make_venv_pins():
    """docs/ros.md installs requirements-ros.txt beside a ROS 2 install: the versions of the venv the
    tests ran in (numba's above all: the kernels' compile options and the bit-for-bit claims)."""
    def pins(name):
        lines = (ROOT / name).read_text().splitlines()
        return dict(line.split("==") for line in lines if line and not line.startswith("#"))
    ros, venv = pins("requirements-ros.txt"), pins("requirements.txt")
    assert {"numba", "llvmlite", "rosbags", "control"} <= set(ros)
    assert {k: venv.get(k) for k in ros} == ros
