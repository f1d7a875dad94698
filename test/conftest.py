"""Test-session setup shared by every test directory.

Runs at import time, before any test module (or anything it imports) can load
rclpy: discovery stays on this machine, and each pytest session gets its own
ROS domain so concurrent sessions (two checkouts, CI jobs) never see each other.
"""
import os

import pytest

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
# Domain 1..100 (all valid on Linux), derived from this session's pid; an explicit
# HFV_TEST_ROS_DOMAIN_ID wins (e.g. to attach `ros2 topic echo` to a test run).
os.environ["ROS_DOMAIN_ID"] = os.environ.get("HFV_TEST_ROS_DOMAIN_ID", str(1 + os.getpid() % 100))


def pytest_addoption(parser):
    parser.addoption("--run-soak", action="store_true", default=False,
                     help="also run the long tests marked 'soak' (make soak)")


def pytest_configure(config):
    config.addinivalue_line("markers", "soak: long-running test, only with --run-soak")


def pytest_collection_modifyitems(config, items):
    if config.getoption("--run-soak"):
        return
    skip = pytest.mark.skip(reason="soak test: run with --run-soak (make soak)")
    for item in items:
        if "soak" in item.keywords:
            item.add_marker(skip)
