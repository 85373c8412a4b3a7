"""The vcan set is collected only in a vcan session (``tests/vcan/run_vcan_tests.sh``).

A plain ``python -m pytest`` from the repository root collects nothing here:
these tests need SocketCAN (a VM, this machine's kernel has no AF_CAN) or boot
VMs themselves. run_vcan_tests.sh sets ``SNAKE_VCAN_SESSION=1`` and runs pytest
twice: on the host for the runner's own tests (``HOST_SIDE``), and inside one
VM (``vm_run.py`` sets ``SNAKE_VCAN_GUEST=1``) for all the others.

``test_vcan_hardware_launch.py`` (the plain-Python starter's hardware stack with
``emulator:=true`` on vcan0) runs only with ``VCAN_SET=hardware``: under TCG on a
loaded host its stack start took over 7 min, too long and too uncertain for every
CI run yet (issue 15, left open).
"""
from __future__ import annotations

import os

import pytest

HOST_SIDE = frozenset({'test_vcan_runner.py'})
OPT_IN = {'test_vcan_hardware_launch.py': 'hardware'}    # file -> the VCAN_SET that runs it
IN_SESSION = os.environ.get('SNAKE_VCAN_SESSION') == '1'
IN_GUEST = os.environ.get('SNAKE_VCAN_GUEST') == '1'


def pytest_ignore_collect(collection_path, config):
    if collection_path.suffix != '.py' or not collection_path.name.startswith('test_'):
        return None
    if not IN_SESSION:
        return True
    if collection_path.name in OPT_IN and os.environ.get('VCAN_SET') != OPT_IN[collection_path.name]:
        return True
    return (collection_path.name in HOST_SIDE) == IN_GUEST


def pytest_collection_modifyitems(config, items):
    """In the guest, of the bridge's back-to-back suite only the tests marked ``kernel_can``:
    the rest is the bridge's logic, the same on any bus, proven on the host's virtual bus."""
    suite, kept = [], []
    for item in items:
        in_suite = item.path.name == 'test_vcan_back2back.py'
        (kept if not in_suite or item.get_closest_marker('kernel_can') else suite).append(item)
    if suite and not any(item.path.name == 'test_vcan_back2back.py' for item in kept):
        raise pytest.UsageError('no back-to-back test is marked kernel_can: the guest would '
                                'run none of the suite')
    if suite:
        config.hook.pytest_deselected(items=suite)
        items[:] = kept


@pytest.fixture(scope='session')
def vcan_ros_settings() -> dict:
    """The ROS environment of the whole VM session.

    The guest has no network and runs nothing else, so one domain for all
    tests is isolated enough, and it lets node processes that live for a
    whole test module meet each test's probe node (``ros_node``).
    """
    return {
        'ROS_DOMAIN_ID': os.environ.get('ROS_DOMAIN_ID', '0'),
        'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST',
        'RMW_IMPLEMENTATION': os.environ.get('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp'),
        'PYTHONUNBUFFERED': '1',
    }


@pytest.fixture
def ros_env(monkeypatch, vcan_ros_settings) -> dict:
    """Overrides the root ``ros_env``: the session's fixed domain instead of a leased one."""
    for key, value in vcan_ros_settings.items():
        monkeypatch.setenv(key, value)
    return dict(os.environ)


@pytest.fixture(scope='session')
def root_conftest(request):
    """The repository's root conftest module, for its NodeProcess (module-scoped launches)."""
    module = request.config.pluginmanager.get_plugin(
        str(request.config.rootpath / 'conftest.py'))
    if module is None:
        pytest.fail(f'root conftest.py not loaded (rootdir {request.config.rootpath})')
    return module
