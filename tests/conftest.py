"""Shared pytest fixtures.

Every test that touches DDS takes ``ros_env``: a ROS_DOMAIN_ID of its own (<= 232), discovery
limited to localhost, and ROS_HOME / ROS_LOG_DIR inside the test's tmp dir. Subprocesses started
by the test inherit it through ``os.environ``.

tests/ itself is on ``sys.path`` (whatever pytest's import mode): test harness modules that are
not part of any package (``loopback``) are imported as top-level names.
"""
import itertools
import os
import sys

import pytest

_TESTS = os.path.dirname(os.path.abspath(__file__))
if _TESTS not in sys.path:
    sys.path.insert(0, _TESTS)

# Spread pytest-xdist workers / parallel invocations over disjoint domain ranges.
_BASE = 10 + (os.getpid() % 11) * 20
_domains = itertools.count()


def next_domain_id() -> int:
    return _BASE + (next(_domains) % 20)   # 10..229


@pytest.fixture
def ros_env(tmp_path, monkeypatch):
    env = {
        'ROS_DOMAIN_ID': str(next_domain_id()),
        'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST',
        'ROS_HOME': str(tmp_path / 'ros_home'),
        'ROS_LOG_DIR': str(tmp_path / 'ros_log'),
        'RMW_IMPLEMENTATION': os.environ.get('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp'),
    }
    for k, v in env.items():
        monkeypatch.setenv(k, v)
    return env


@pytest.fixture(autouse=True)
def _torch_single_thread():
    """Two cores are shared by the whole suite: keep torch from oversubscribing."""
    try:
        import torch
    except ImportError:
        yield
        return
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)
