"""Test-session setup shared by every test directory.

Runs at import time, before any test module (or anything it imports) can load rclpy: the
package's process policy (:func:`hfv_plant.ros.environment.configure`: discovery on this
machine only), and the ROS domains the tests use:

- ``ROS_DOMAIN_ID`` set by the user (``ROS_DOMAIN_ID=30 make test``): every test runs on it,
  e.g. to watch a test with ``ros2 topic echo``;
- unset (``make test``, CI): each ROS test gets a fresh domain in 1..100, skipping any on
  which another node already talks (a concurrent session), starting from one derived from
  this session's pid. What one test leaves behind (a node process still exiting, a latched
  announcement) then never reaches the next.
"""
import os

import pytest

from hfv_plant.ros import environment

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"  # whatever the shell says: tests stay on loopback
environment.configure()
_USER_DOMAIN = os.environ.get("ROS_DOMAIN_ID") or None
os.environ["ROS_DOMAIN_ID"] = _USER_DOMAIN or str(1 + os.getpid() % 100)


def pytest_sessionstart(session):
    """The compiled kernels (the AOT build and numba's cache) before any test (and the node
    processes tests start) needs them: a cold build costs a minute or two, once, here."""
    from hfv_control.tools.warm import build_aot, warm
    build_aot()
    warm()


def pytest_sessionfinish(session, exitstatus):
    """The Fast DDS shared-memory files of the node processes the tests killed (SIGKILL), which
    would otherwise stay in /dev/shm until the next reboot."""
    environment.clean_shared_memory()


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


# --- ROS tests: a domain of their own per test --------------------------------------

_SESSION_DOMAIN = int(os.environ["ROS_DOMAIN_ID"])
_domains_used: list[int] = []


def _domain_busy(domain_id: int, listen_s: float = 0.3) -> bool:
    """True when some other ROS node is already on ``domain_id`` (on this machine)."""
    import time

    import rclpy
    from rclpy.context import Context

    ctx = Context()
    rclpy.init(context=ctx, args=[], domain_id=domain_id)
    node = None
    try:
        node = rclpy.create_node("hfv_test_domain_probe", context=ctx, enable_rosout=False,
                                 start_parameter_services=False)
        deadline = time.monotonic() + listen_s
        while time.monotonic() < deadline:
            if any(name != "hfv_test_domain_probe" for name, _ in node.get_node_names_and_namespaces()):
                return True
            time.sleep(0.05)
        return False
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown(context=ctx)


def next_domain() -> int:
    """A fresh ROS domain (1..100) no other node talks on, or the user's ``ROS_DOMAIN_ID``."""
    if _USER_DOMAIN is not None:
        return int(_USER_DOMAIN)
    start = _domains_used[-1] if _domains_used else _SESSION_DOMAIN - 1
    for i in range(1, 101):
        candidate = 1 + (start + i - 1) % 100
        if not _domain_busy(candidate):
            _domains_used.append(candidate)
            return candidate
    pytest.fail("no free ROS domain in 1..100 on this machine")


@pytest.fixture(scope="module")
def module_ros_domain():
    """A domain for a module's fixture that outlives one test (processes started once a module)."""
    return next_domain()


@pytest.fixture
def ros_domain(monkeypatch):
    """This test's own ROS domain, exported as ``ROS_DOMAIN_ID`` with LOCALHOST discovery.

    Each ROS test gets a fresh domain (1..100), so what one test leaves behind
    (a node process still exiting, a latched announcement) never reaches the
    next; a domain on which another node already talks (a concurrent session)
    is skipped. Node processes started by the test inherit both variables. A
    ``ROS_DOMAIN_ID`` the user set pins every test to that domain instead.
    """
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    domain = next_domain()
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain))
    return domain


@pytest.fixture
def ros_context(ros_domain):
    """An initialised rclpy Context of this test's own (on its own domain); shut down after."""
    import rclpy
    from rclpy.context import Context

    ctx = Context()
    rclpy.init(context=ctx, args=[], domain_id=ros_domain)
    yield ctx
    rclpy.try_shutdown(context=ctx)
