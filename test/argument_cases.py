"""Command lines whose parameters rcl and hfv_plant.ros_arguments must read alike (``{tmp}``: a
folder holding the files of :func:`write_files`). Not a test module."""
from __future__ import annotations

from pathlib import Path

FILES = {
    "launch.yaml": """\
/**:
  ros__parameters:
    law: hybrid
    a: 5
    lockstep:
      wait_for: !!python/tuple
      - controller
      - recorder
veh1:
  controller:
    ros__parameters:
      b: 1.5
/*/controller:
  ros__parameters:
    c: "x"
controller:
  ros__parameters:
    d: [1, 2]
""",
}

CASES = [
    (["-p", "law:=nominal"], "controller"),
    (["-p", "controller:law:=nominal"], "controller"),
    (["-p", "controller:law:=nominal"], "observer"),
    (["-p", "controller:law:=nominal", "-r", "__ns:=/veh1"], "controller"),
    (["-p", "controller:law:=nominal", "--params-file", "{tmp}/launch.yaml"], "controller"),
    (["--params-file", "{tmp}/launch.yaml", "-p", "controller:law:=nominal"], "controller"),
    (["--params-file", "{tmp}/launch.yaml", "-r", "__ns:=/veh1"], "controller"),
    (["--params-file", "{tmp}/launch.yaml", "-r", "__ns:=/veh2"], "controller"),
    (["-p", "a:=5", "-p", "b:=5.0", "-p", "c:=1e-3", "-p", "d:='5'", "-p", "e:=yes", "-p", "f:=0x10", "-p", "g:=010",
      "-p", "h:=.inf", "-p", "i:=[1,2]", "-p", "j:=[a,b]", "-p", "k:=[1.0,2.5]", "-p", "l:=Off", "-p", "m:=1_000",
      "-p", "n:=~", "-p", "o:=nan", "-p", "p:=-5"], "x"),
    (["-r", "__node:=controller2", "-p", "controller2:law:=nominal", "-p", "controller:w:=1"], "controller"),
    (["-r", "controller:__node:=c3", "-r", "__node:=c4"], "controller"),
]


def write_files(folder: Path) -> None:
    for name, text in FILES.items():
        (folder / name).write_text(text)
