"""Test-session setup shared by every test directory.

Runs at import time, before any test module (or anything it imports) can load rclpy: the
package's process policy (:func:`hfv_ros.environment.configure`: discovery on this
machine only), and the ROS domains the tests use:

- ``ROS_DOMAIN_ID`` set by the user (``ROS_DOMAIN_ID=30 make test``): every test runs on it,
  e.g. to watch a test with ``ros2 topic echo``;
- unset (``make test``, CI): each ROS test gets a fresh domain in 1..100 (under pytest-xdist,
  in its worker's own slice of that range), skipping any on which another node already talks
  (a concurrent session), starting from one derived from this session's pid. What one test
  leaves behind (a node process still exiting, a latched announcement) then never reaches the
  next.
"""
import inspect
import os
import signal
import sys
from pathlib import Path

import pytest

from hfv_ros import environment

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"  # whatever the shell says: tests stay on loopback
environment.configure()
# A session started with SIGINT ignored (a background job of a shell without job control: `make
# test &` in a script) hands that to every process it starts (ignored signals stay ignored across
# exec), and a `ros2 launch` started so may never answer the Ctrl-C its test sends: twice here it
# printed nothing (not even launch's "user interrupted") until it was killed 30 s later.
if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)
#: The user's ROS_DOMAIN_ID, if any: not one this session set for itself (pytest-xdist's workers
#: inherit the controller's environment, HFV_TEST_DOMAIN says it was the session's)
_USER_DOMAIN = None if os.environ.get("HFV_TEST_DOMAIN") else (os.environ.get("ROS_DOMAIN_ID") or None)
#: pytest-xdist's workers (pytest -n N, where it is installed) share the domains out: worker i of n
#: takes its own slice of 1..100
_WORKER = int(os.environ.get("PYTEST_XDIST_WORKER", "gw0")[2:] or 0)
_WORKERS = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1") or 1)
_SLICE = range(1 + _WORKER * (100 // _WORKERS), 1 + (_WORKER + 1) * (100 // _WORKERS))
os.environ["ROS_DOMAIN_ID"] = _USER_DOMAIN or str(_SLICE[os.getpid() % len(_SLICE)])
if _USER_DOMAIN is None:
    os.environ["HFV_TEST_DOMAIN"] = "1"

# --- tiers ------------------------------------------------------------------------------------
#: ``make test-fast``: the pure core alone (test/unit), and rclpy never imported (a test that needs
#: it belongs to test/integration or test/reliability).
FAST = os.environ.get("HFV_TEST_TIER") == "fast"
HERE = Path(__file__).resolve().parent
#: Fixtures that make a test a ROS test (a domain of its own, rclpy), or one that runs processes.
ROS_FIXTURES = {"ros_domain", "ros_context", "module_ros_domain", "workspace"}
PROCESS_FIXTURES = {"workspace"}
#: A test slower than this (s) on an idle 2-core machine is marked slow here, by name (the
#: durations pytest prints at the end of make test say which): make test-fast leaves them out.
SLOW = {"test_a_restarted_node_rejoins_a_realtime_run", "test_observer_killed_mid_flight_controller_falls_back"
        "_and_the_flight_goes_on", "test_offline_demo_prints_the_core_numbers"}


class _NoRclpy:
    """An import hook refusing rclpy (the fast tier's promise)."""

    def find_spec(self, name, path=None, target=None):
        if name == "rclpy" or name.startswith("rclpy."):
            raise ImportError(f"make test-fast never imports {name}: this test belongs to test/integration")
        return None


if FAST:
    sys.meta_path.insert(0, _NoRclpy())


def pytest_ignore_collect(collection_path, config):
    """The fast tier collects test/unit only (the other folders' modules import rclpy)."""
    if FAST and collection_path.is_dir() and collection_path.parent == HERE and collection_path.name != "unit":
        return True
    if FAST and collection_path.is_file() and collection_path.parent == HERE and collection_path.suffix == ".py" \
            and collection_path.name.startswith("test_"):
        return True
    return None


def pytest_sessionstart(session):
    """The compiled kernels (the AOT build and numba's cache) before any test (and the node
    processes tests start) needs them: a cold build costs a minute or two, once, here (by
    pytest-xdist's controller, not by each worker)."""
    if hasattr(session.config, "workerinput"):
        return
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
    config.addinivalue_line("markers", "ros: a ROS test (its own domain, rclpy): added from the test's fixtures")
    config.addinivalue_line("markers", "subprocess: runs the package's executables or tools: added from the test")
    config.addinivalue_line("markers", "slow: over ~15 s on an idle 2-core machine")
    # pytest-xdist's own (make test runs with it); declared here too for a pytest without it
    config.addinivalue_line("markers", "xdist_group(name): under pytest-xdist --dist loadgroup, on one worker")
    config.addinivalue_line("markers", "realtime: flies in real time; make test runs these one at a time, after the"
                                       " others (a busy neighbour would make them miss their rate)")


def _runs_processes(item) -> bool:
    """The test starts processes: a fixture that does, or ``subprocess`` in its own body."""
    if PROCESS_FIXTURES & set(getattr(item, "fixturenames", ())):
        return True
    try:
        return "subprocess." in inspect.getsource(item.function)
    except (OSError, TypeError, AttributeError):
        return False


def pytest_collection_modifyitems(config, items):
    for item in items:
        names = set(getattr(item, "fixturenames", ()))
        if names & ROS_FIXTURES:
            item.add_marker(pytest.mark.ros)
        if _runs_processes(item):
            item.add_marker(pytest.mark.subprocess)
        if getattr(item, "originalname", None) in SLOW:
            item.add_marker(pytest.mark.slow)
    # the realtime flights last, one after another, once the others' processes are gone (make test
    # runs them in a pytest of their own, after the others' workers)
    items[:] = [i for i in items if "realtime" not in i.keywords] + [i for i in items if "realtime" in i.keywords]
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
    last = _domains_used[-1] if _domains_used else _SESSION_DOMAIN
    at = _SLICE.index(last) if last in _SLICE else 0
    for i in range(1, len(_SLICE) + 1):
        candidate = _SLICE[(at + i) % len(_SLICE)]
        if not _domain_busy(candidate):
            _domains_used.append(candidate)
            return candidate
    pytest.fail(f"no free ROS domain in {_SLICE.start}..{_SLICE.stop - 1} on this machine")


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
