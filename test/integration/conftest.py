"""Fixtures of the integration tests."""
import pytest

import workspace as ws_module


@pytest.fixture(scope="session")
def workspace(tmp_path_factory):
    """The package built with colcon once a session (test/integration/workspace.py)."""
    return ws_module.build(tmp_path_factory)
