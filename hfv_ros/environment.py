"""Where this package's ROS processes look for each other: one place, called by every entry point.

:func:`configure` runs before ``rclpy.init`` in every node executable, every tool that starts
ROS nodes (the runner, the player, the demo) and the test session. Nothing here happens at import.
"""
from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path
from typing import MutableMapping

#: Fast DDS profile of every hfv_control process: a short writer heartbeat, so that a node
#: restarted mid-flight (or a late ``ros2 topic echo`` given this file) is served at once.
FASTDDS_PROFILE = Path(__file__).with_name("fastdds.xml")

#: Discovery stays on this machine unless the user chose otherwise (e.g. SUBNET for
#: hardware in the loop on another computer): the default range multicasts on every interface.
DISCOVERY_RANGE = "LOCALHOST"


def configure(environ: MutableMapping[str, str] | None = None) -> MutableMapping[str, str]:
    """Set the discovery range and the Fast DDS profile in ``environ`` (default ``os.environ``)
    unless the user has set them; returns ``environ`` (children started with it inherit both)."""
    env = os.environ if environ is None else environ
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", DISCOVERY_RANGE)
    env.setdefault("FASTRTPS_DEFAULT_PROFILES_FILE", str(FASTDDS_PROFILE))
    return env


def domain_id(environ: MutableMapping[str, str] | None = None) -> int:
    """The ROS domain this process is on (``ROS_DOMAIN_ID``, 0 when unset), for messages."""
    env = os.environ if environ is None else environ
    try:
        return int(env.get("ROS_DOMAIN_ID", "") or 0)
    except ValueError:
        return 0


def clean_shared_memory(timeout_s: float = 20.0) -> int | None:
    """Remove the Fast DDS shared-memory files in ``/dev/shm`` that no process holds any more
    (``fastdds shm clean``), which a process killed by a signal leaves behind (about 0.5 MB
    each, until the next reboot). Returns the number of segments removed, or None when the tool
    is not there (another middleware, a trimmed install) or fails. Files a live process holds
    are left alone, whoever it belongs to."""
    tool = Path(sys.executable).with_name("fastdds")
    found = str(tool) if tool.exists() else shutil.which("fastdds")
    if found is None:
        return None
    try:
        out = subprocess.run([found, "shm", "clean"], capture_output=True, text=True, timeout=timeout_s,
                             env=configure(dict(os.environ)))
    except (OSError, subprocess.SubprocessError):
        return None
    m = re.search(r"(\d+) zombie segments cleaned", out.stdout)
    return int(m.group(1)) if out.returncode == 0 and m else None
