"""Fixtures shared by every test in the repository.

Node tests run the installed executables (what ``ros2 run`` would run) as real
separate processes, the way launch_testing does on a full ROS install.  Each
test gets a ROS domain id of its own, locked with a file so that concurrent
test runs on the same machine never see each other's nodes, and DDS discovery
stays on the loopback interface (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``).
Tests wait on conditions with deadlines, never on fixed sleeps.
"""
from __future__ import annotations

import fcntl
import os
import pathlib
import random
import re
import signal
import subprocess
import threading
import time
from typing import Callable, Iterable

import pytest

REPO_ROOT = pathlib.Path(__file__).resolve().parent
INSTALL_DIR = REPO_ROOT / 'ros2_ws' / 'install'
_DOMAIN_LOCK_DIR = pathlib.Path('/tmp/snake-ros-domains')
# Fast DDS computes ports from the domain id; 0..101 is the portable range.
# 0 is everyone's default and 37 the demo's, so tests avoid both.
_TEST_DOMAINS = [d for d in range(1, 102) if d != 37]


def installed_executable(package: str, executable: str) -> pathlib.Path:
    """Path of ``ros2 run <package> <executable>`` in the colcon install tree."""
    path = INSTALL_DIR / package / 'lib' / package / executable
    if not os.access(path, os.X_OK):
        pytest.fail(f'{path} is missing: run `make setup` (colcon build) first')
    return path


def format_parameter(value) -> str:
    """A Python value as the YAML text ``--ros-args -p name:=value`` expects."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, (list, tuple)):
        return '[' + ', '.join(format_parameter(v) for v in value) + ']'
    if isinstance(value, float):
        return repr(value)
    return str(value)


class _DomainLease:
    """A ROS domain id held exclusively (flock) until released."""

    def __init__(self):
        _DOMAIN_LOCK_DIR.mkdir(parents=True, exist_ok=True)
        candidates = list(_TEST_DOMAINS)
        random.Random(os.getpid() ^ time.monotonic_ns()).shuffle(candidates)
        for domain in candidates:
            handle = open(_DOMAIN_LOCK_DIR / f'{domain}.lock', 'w')
            try:
                fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                handle.close()
                continue
            self.domain_id = domain
            self._handle = handle
            return
        raise RuntimeError('no free ROS domain id for this test')

    def release(self):
        fcntl.flock(self._handle, fcntl.LOCK_UN)
        self._handle.close()


@pytest.fixture
def ros_env(monkeypatch) -> Iterable[dict]:
    """Environment for ROS processes of this test: own domain id, loopback only.

    Also applied to ``os.environ`` so that in-process rclpy uses it.
    """
    lease = _DomainLease()
    settings = {
        'ROS_DOMAIN_ID': str(lease.domain_id),
        'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST',
        'RMW_IMPLEMENTATION': os.environ.get('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp'),
        'PYTHONUNBUFFERED': '1',
    }
    for key, value in settings.items():
        monkeypatch.setenv(key, value)
    try:
        yield dict(os.environ)
    finally:
        lease.release()


class NodeProcess:
    """An installed executable running as a child process, output captured."""

    def __init__(self, command: list[str], env: dict, cwd: pathlib.Path | None = None):
        self.command = command
        self._lines: list[str] = []
        self._changed = threading.Condition()
        self.proc = subprocess.Popen(
            command, env=env, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
            text=True, bufsize=1, start_new_session=True)
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self):
        for line in self.proc.stdout:
            with self._changed:
                self._lines.append(line)
                self._changed.notify_all()
        with self._changed:
            self._changed.notify_all()

    def output(self) -> str:
        with self._changed:
            return ''.join(self._lines)

    def wait_for_output(self, pattern: str, timeout: float = 20.0) -> re.Match:
        """Wait until the output matches ``pattern`` (regex); fail with the output."""
        regex = re.compile(pattern)
        deadline = time.monotonic() + timeout
        with self._changed:
            while True:
                match = regex.search(''.join(self._lines))
                if match:
                    return match
                remaining = deadline - time.monotonic()
                if remaining <= 0 or (self.proc.poll() is not None and not self._reader.is_alive()):
                    break
                self._changed.wait(min(remaining, 0.2))
        pytest.fail(f'{pattern!r} not seen in the output of {self.command[0]} '
                    f'(exit code {self.proc.poll()}):\n{self.output()}')

    def wait_exit(self, timeout: float) -> int | None:
        try:
            return self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            return None

    def stop(self, sig: int = signal.SIGINT, timeout: float = 10.0) -> int:
        """Send ``sig``; escalate to SIGKILL after ``timeout``; return the exit code."""
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            if self.wait_exit(timeout) is None:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(5.0)
        self._reader.join(5.0)
        return self.proc.returncode


@pytest.fixture
def launch_node(ros_env) -> Iterable[Callable[..., NodeProcess]]:
    """Factory: ``launch_node(pkg, exe, *args, params=None, name=None)``.

    Runs ``ros2_ws/install/<pkg>/lib/<pkg>/<exe> args --ros-args -p k:=v ...``
    with the test's ROS environment; every process is stopped at teardown.
    """
    started: list[NodeProcess] = []

    def launch(package: str, executable: str, *args: str, params: dict | None = None,
               name: str | None = None, env: dict | None = None) -> NodeProcess:
        command = [str(installed_executable(package, executable)), *args]
        ros_args = []
        if name:
            ros_args += ['-r', f'__node:={name}']
        for key, value in (params or {}).items():
            ros_args += ['-p', f'{key}:={format_parameter(value)}']
        if ros_args:
            command += ['--ros-args', *ros_args]
        process = NodeProcess(command, {**ros_env, **(env or {})})
        started.append(process)
        return process

    yield launch
    for process in started:
        process.stop()


@pytest.fixture
def ros_node(ros_env):
    """An in-process rclpy node on the test's domain, with waiting helpers."""
    import rclpy  # pinned in requirements.txt: missing is an error, not a skip
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=int(ros_env['ROS_DOMAIN_ID']))

    class TestNode(Node):
        def spin_until(self, predicate: Callable[[], bool], timeout: float) -> bool:
            """Spin until ``predicate()`` is true; False if the deadline passed."""
            deadline = time.monotonic() + timeout
            while not predicate():
                if time.monotonic() > deadline:
                    return False
                executor.spin_once(timeout_sec=0.05)
            return True

        def collect(self, msg_type, topic: str, qos=10) -> list:
            """Subscribe and return the list that received messages are appended to."""
            received: list = []
            self.create_subscription(msg_type, topic, received.append, qos)
            return received

        def wait_for_match(self, entity, timeout: float = 10.0) -> bool:
            """Wait until a publisher has a subscriber or a subscription a publisher."""
            if hasattr(entity, 'get_subscription_count'):
                return self.spin_until(lambda: entity.get_subscription_count() > 0, timeout)
            return self.spin_until(lambda: entity.get_publisher_count() > 0, timeout)

        def call(self, srv_type, service: str, request, timeout: float = 10.0,
                 attempts: int = 2):
            """Call a service, waiting for it first; raise TimeoutError on no answer.

            A request sent just after discovery can lose its response (Fast DDS:
            "failed to send response (timeout)" while the client's response reader
            is not matched yet), so an unanswered call is sent again, up to
            ``attempts`` times. Only for idempotent requests, as all of ours are.
            """
            client = self.create_client(srv_type, service)
            try:
                if not self.spin_until(client.service_is_ready, timeout):
                    raise TimeoutError(f'service {service} not available')
                for _ in range(attempts):
                    future = client.call_async(request)
                    if self.spin_until(future.done, timeout):
                        return future.result()
                    client.remove_pending_request(future)
                raise TimeoutError(f'service {service} did not answer {attempts} requests')
            finally:
                self.destroy_client(client)

    node = TestNode('snake_test_probe', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        yield node
    finally:
        executor.shutdown()
        node.destroy_node()
        context.try_shutdown()


# -- bags: a recorder fed by the test ----------------------------------------------------
class Recording:
    """The installed ``record`` (``recorder``, a NodeProcess) and this test's reliable,
    deep /joint_states ``publisher``; ``qos``: that QoS, for more publishers."""

    def __init__(self, publisher, recorder: NodeProcess, qos):
        self.publisher, self.recorder, self.qos = publisher, recorder, qos

    def publish_numbered(self, k: int, joint_names, stamp) -> None:
        """A /joint_states message whose first position is ``k`` (to find gaps, order)."""
        from sensor_msgs.msg import JointState
        n = len(joint_names)
        msg = JointState(name=list(joint_names), position=[float(k)] + [0.0] * (n - 1),
                         velocity=[0.0] * n, effort=[0.0] * n)
        msg.header.stamp = stamp
        self.publisher.publish(msg)


@pytest.fixture
def start_recording(ros_node, launch_node):
    """Factory: ``start_recording(bag_path, *record_args, ready=regex)`` runs the installed
    ``record --output bag_path *record_args``, waits for its ``ready`` line and for its
    subscription to match this test's /joint_states publisher: a Recording."""
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    from snake_description.interface import JOINT_STATES_TOPIC

    # Deep and reliable: every message published in a test must reach the recorder.
    reliable = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                          reliability=ReliabilityPolicy.RELIABLE)

    def start(bag_path, *record_args: str, ready: str | None = None) -> Recording:
        publisher = ros_node.create_publisher(JointState, JOINT_STATES_TOPIC, reliable)
        recorder = launch_node('snake_energy', 'record', '--output', str(bag_path), *record_args)
        recorder.wait_for_output(ready or rf'recording {JOINT_STATES_TOPIC} ', timeout=30)
        assert ros_node.wait_for_match(publisher, 10)
        return Recording(publisher, recorder, reliable)
    return start


# -- CI: a skip is a failure ------------------------------------------------------------
@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config, items):
    """Mark ``real_time`` every test that runs ROS nodes (it takes ``ros_env``): with the
    tests marked so by hand (a rig paced on the wall clock), ``make test`` runs them one
    at a time after the rest, which runs on both cores side by side (``-m 'not
    real_time'``, pytest-xdist): logic on a simulated clock gives the same result under
    any load, while processes that keep time with each other are what a load disturbs.
    Runs before ``-m`` selects."""
    for item in items:
        if 'ros_env' in getattr(item, 'fixturenames', ()):
            item.add_marker(pytest.mark.real_time)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    """Under ``CI=true`` a skipped test fails: every dependency of the suite is pinned in
    requirements.txt and installed by ``make setup``, so a skip in CI can only mean a
    broken install or machine, and a suite that passes by skipping proves nothing."""
    outcome = yield
    report = outcome.get_result()
    if os.environ.get('CI') == 'true' and report.skipped and not hasattr(report, 'wasxfail'):
        reason = report.longrepr[2] if isinstance(report.longrepr, tuple) else report.longrepr
        report.outcome = 'failed'
        report.longrepr = f'skipped under CI=true, which counts as a failure: {reason}'
