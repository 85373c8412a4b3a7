"""Every node executable stops the way ROS 2 users stop it (issue 15, defects 1 and 2).

Run as installed (what ``ros2 run`` and launch run), each process in a session and
process group of its own, signalled as a terminal or launch would:

* ``sigint_twice``: SIGINT to the process group, then another 0.2 s later (a terminal
  Ctrl-C reaches every process of ``ros2 launch``, then launch sends each child its own);
* ``sigterm``: SIGTERM (launch's escalation, ``docker stop``, systemd);
* ``sigint``: one SIGINT.

Each kind is tried :data:`TRIES` times per executable at varied moments. A fifth are
signalled during start-up: 0-0.3 s after the process has its stop handlers (SIGTERM
appears in ``SigCgt``: its package's ``__init__`` ran, see
``snake_description.node_runner``), unless the ready line comes first; they land while
it imports, initialises rclpy or builds the node. The rest are signalled after the ready
line, at once or while it spins. Every try must exit 0 with no traceback and no error
line. The first milliseconds of the interpreter (site, the entry-point lookup), before
any of our code runs, keep Python's default behaviour and are not tried.

The tries of different executables run concurrently, :data:`CONCURRENCY` at a time, each
process on a ROS domain of its own (the root conftest's domain leases). A bad ``-p`` at
start gives one line ``<executable>: <reason>`` on stderr and exit code 2.
"""
from __future__ import annotations

import dataclasses
import os
import queue
import random
import re
import signal
import subprocess
import threading
import time
import zlib

import pytest

from conftest import _DomainLease, installed_executable

pytestmark = pytest.mark.slow

TRIES = int(os.environ.get('SNAKE_SHUTDOWN_TRIES', '20'))
CONCURRENCY = 4             # processes at a time, each on its own domain
SIGNAL_SPACING_S = 0.2      # the issue's: launch's SIGINT follows the terminal's by ~0.2 s
READY_TIMEOUT_S = 60.0      # a deadline, not a wait: a loaded machine starts slowly
EXIT_TIMEOUT_S = 20.0
BEFORE_READY_FRACTION = 0.2
# On a try that signals after the ready line: at once, or up to this long into the spin
# (timer callbacks, publishing, discovery running).
SPIN_DELAY_MAX_S = 0.5

# A virtual bus of its own per process: python-can's virtual bus does not cross processes.
_VIRTUAL = ['interface:=virtual', 'channel:=shutdown_test']


@dataclasses.dataclass(frozen=True)
class Executable:
    package: str
    name: str
    ready: str                  # regex on stdout + stderr: the node is spinning
    parameters: tuple = ()      # -p values
    arguments: tuple = ()       # before --ros-args; '{bag}' is a fresh directory

    def command(self, bag_dir: str, extra_parameters=()) -> list[str]:
        command = [str(installed_executable(self.package, self.name)),
                   *(a.format(bag=bag_dir) for a in self.arguments)]
        parameters = [*self.parameters, *extra_parameters]
        if parameters:
            command += ['--ros-args', *[x for p in parameters for x in ('-p', p)]]
        return command


EXECUTABLES = {e.name: e for e in [
    Executable('snake_gait', 'gait_node', r'\[gait_node\]: gait_node: \d+ joints'),
    Executable('snake_energy', 'energy_monitor', r'\[energy_monitor\]: energy_monitor: window'),
    Executable('snake_sim', 'sim_node', r'\[sim_node\]: sim_node: \d+ links'),
    Executable('snake_energy', 'record', r'record: recording to', arguments=('--output', '{bag}')),
    Executable('snake_sim', 'terrain_estimator',
               r'\[terrain_estimator\]: terrain_estimator: window'),
    Executable('snake_gait', 'gait_tuner', r'\[gait_tuner\]: gait_tuner: target'),
    Executable('snake_hw_bridge', 'bridge_node', r'\[bridge_node\]: bridge_node: virtual',
               parameters=tuple(_VIRTUAL)),
    Executable('snake_hw_bridge', 'module_emulator',
               r'\[module_emulator\]: body model', parameters=tuple(_VIRTUAL)),
    # Watchdogs widened as in the other loopback tests: on shared cores a late cycle is an
    # error log ('module 1 stale'), which is not what this test is about.
    Executable('snake_hw_bridge', 'bridge_loopback', r'\[bridge_node\]: bridge_node: virtual',
               parameters=('feedback_timeout_cycles:=200', 'status_timeout_s:=5.0',
                           'watchdog_timeout_s:=2.0')),
]}

STOPS = {
    'sigint_twice': (signal.SIGINT, signal.SIGINT),
    'sigterm': (signal.SIGTERM,),
    'sigint': (signal.SIGINT,),
}


class Process:
    """One try: the executable in a new session, stdout and stderr read apart."""

    def __init__(self, command: list[str], env: dict):
        self.started = time.monotonic()
        self.proc = subprocess.Popen(command, env=env, stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True, bufsize=1,
                                     start_new_session=True)
        self._changed = threading.Condition()
        self.stdout: list[str] = []
        self.stderr: list[str] = []
        self._readers = [threading.Thread(target=self._read, args=(stream, lines), daemon=True)
                         for stream, lines in ((self.proc.stdout, self.stdout),
                                               (self.proc.stderr, self.stderr))]
        for reader in self._readers:
            reader.start()

    def _read(self, stream, lines):
        for line in stream:
            with self._changed:
                lines.append(line)
                self._changed.notify_all()
        with self._changed:
            self._changed.notify_all()

    def wait_for(self, pattern: str, timeout: float) -> bool:
        """Until the output matches ``pattern``, the process ends, or ``timeout`` passes."""
        regex = re.compile(pattern)
        deadline = time.monotonic() + timeout
        with self._changed:
            while not regex.search(''.join(self.stdout + self.stderr)):
                remaining = deadline - time.monotonic()
                if remaining <= 0 or not any(r.is_alive() for r in self._readers):
                    return False
                self._changed.wait(remaining)
            return True

    def wait_until_catching(self, sig: int, timeout: float) -> bool:
        """Until the process has a handler for ``sig`` (``SigCgt`` in /proc), or it ends."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and self.proc.poll() is None:
            try:
                with open(f'/proc/{self.proc.pid}/status') as status:
                    caught = next(int(line.split()[1], 16) for line in status
                                  if line.startswith('SigCgt:'))
            except (OSError, StopIteration):
                return False
            if caught >> (sig - 1) & 1:
                return True
            self.runs_for(0.005)
        return False

    def runs_for(self, seconds: float) -> None:
        """Let it run ``seconds`` (the moment of a signal); returns early if it ends."""
        try:
            self.proc.wait(seconds)
        except subprocess.TimeoutExpired:
            pass

    def signal_group(self, sig: int) -> None:
        try:
            os.killpg(self.proc.pid, sig)
        except ProcessLookupError:
            pass

    def finish(self, timeout: float) -> int | None:
        """The exit code, or None after SIGKILL when it did not end within ``timeout``."""
        try:
            code = self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.signal_group(signal.SIGKILL)
            self.proc.wait(10.0)
            code = None
        for reader in self._readers:
            reader.join(5.0)
        return code


_ERROR_MARKS = ('Traceback', 'Error', '[ERROR]', 'Failed to', 'Segmentation fault')


def _error_lines(text: str) -> list[str]:
    """Lines that report a failure: tracebacks, exceptions, error logs, rcl's 'Failed to
    publish' (a context shut down under a publisher)."""
    return [line for line in text.splitlines() if any(m in line for m in _ERROR_MARKS)]


def _plan(executables, tries: int, seed: int):
    """(executable, try number, signal moment) interleaved across executables.

    The moment is ``('before', s)``: that long after the process catches SIGTERM (the
    stop handlers are installed: it is importing or starting) unless the ready line comes
    first, or ``('after', s)``: that long after the ready line.
    """
    rng = random.Random(seed)
    before = max(1, round(tries * BEFORE_READY_FRACTION))
    per_executable = {}
    for executable in executables:
        moments = [('before', rng.uniform(0.0, 0.3)) for _ in range(before)]
        moments += [('after', 0.0 if k % 3 == 0 else rng.uniform(0.0, SPIN_DELAY_MAX_S))
                    for k in range(tries - before)]
        rng.shuffle(moments)
        per_executable[executable] = moments
    return [(executable, k, per_executable[executable][k])
            for k in range(tries) for executable in executables]


def _one_try(executable: Executable, signals, moment, env: dict, bag_dir: str) -> dict:
    process = Process(executable.command(bag_dir), env)
    when, delay = moment
    if when == 'before':
        catching = process.wait_until_catching(signal.SIGTERM, READY_TIMEOUT_S)
        ready = process.wait_for(executable.ready, delay)
    else:
        catching = True
        ready = process.wait_for(executable.ready, READY_TIMEOUT_S)
        if ready and delay:
            process.runs_for(delay)
    alive = process.proc.poll() is None
    for k, sig in enumerate(signals):
        if k:
            process.runs_for(SIGNAL_SPACING_S)
        process.signal_group(sig)
    code = process.finish(EXIT_TIMEOUT_S)
    stderr, stdout = ''.join(process.stderr), ''.join(process.stdout)
    problems = []
    if when == 'after' and not ready:
        problems.append('never ready')
    if not catching:
        problems.append('never caught SIGTERM')
    if not alive:
        problems.append('had ended before the signal')
    if code != 0:
        problems.append(f'exit code {code}')
    problems += _error_lines(stderr) + [f'stdout: {line}' for line in _error_lines(stdout)]
    return {'executable': executable.name, 'moment': f'{when} {delay:.2f} s', 'ready': ready,
            'signalled_before_ready': when == 'before' and not ready,
            'code': code, 'problems': problems, 'stderr': stderr[-3000:]}


def _run_tries(plan, signals, base_env: dict, tmp_path) -> list[dict]:
    jobs: queue.Queue = queue.Queue()
    for k, item in enumerate(plan):
        jobs.put((k, item))
    results: list[dict] = []
    lock = threading.Lock()

    def worker():
        lease = _DomainLease()
        env = {**base_env, 'ROS_DOMAIN_ID': str(lease.domain_id)}
        try:
            while True:
                try:
                    k, (executable, _, moment) = jobs.get_nowait()
                except queue.Empty:
                    return
                result = _one_try(executable, signals, moment, env, str(tmp_path / f'bag{k}'))
                with lock:
                    results.append(result)
        finally:
            lease.release()

    workers = [threading.Thread(target=worker, daemon=True) for _ in range(CONCURRENCY)]
    for thread in workers:
        thread.start()
    for thread in workers:
        thread.join()
    return results


def _report(results) -> str:
    lines = []
    for name in EXECUTABLES:
        mine = [r for r in results if r['executable'] == name]
        failed = [r for r in mine if r['problems']]
        lines.append(f'{name}: {len(failed)} of {len(mine)} failed')
        for r in failed[:3]:
            lines.append(f'  {r["moment"]}: {"; ".join(r["problems"][:4])}')
            lines.append('    ' + r['stderr'][-800:].replace('\n', '\n    '))
    return '\n'.join(lines)


@pytest.mark.parametrize('stop', list(STOPS), ids=list(STOPS))
def test_every_node_exits_0_on_stop_signals(ros_env, tmp_path, stop):
    plan = _plan(list(EXECUTABLES.values()), TRIES, seed=zlib.crc32(stop.encode()))
    results = _run_tries(plan, STOPS[stop], ros_env, tmp_path)
    assert len(results) == len(plan)
    after = [r for r in results if r['moment'].startswith('after')]
    assert all(r['ready'] for r in after), _report(results)
    assert not any(r['problems'] for r in results), _report(results)
    print(f'{stop}: {len(results)} tries, '
          f'{sum(r["signalled_before_ready"] for r in results)} signalled before the ready line')


# (executable, -p values, text of the reason). In the loopback the emulator is built
# first: a bad bridge parameter comes after the emulator's start-up log lines.
BAD_PARAMETERS = [
    ('gait_node', ['omega:=50.0'], 'omega'),
    ('gait_node', ['omega:=fast'], 'omega'),
    ('energy_monitor', ['window_s:=-1.0'], 'window_s'),
    ('sim_node', ['surface:=ice'], 'ice'),
    ('terrain_estimator', ['period_s:=0.0'], 'period_s'),
    ('energy_monitor', ['publish_rate_hz:=0.0'], 'publish_rate_hz'),
    ('gait_tuner', ['target_speed:=-0.05'], 'target_speed'),
    ('gait_tuner', ['alpha_bounds:=[0.5, 0.2]'], 'alpha_bounds'),
    ('bridge_node', [*_VIRTUAL, 'control_rate_hz:=-5.0'], 'control_rate_hz'),
    ('module_emulator', [*_VIRTUAL, 'fault_code:=MELTED'], 'fault_code'),
    ('bridge_loopback', ['fault_code:=MELTED'], 'fault_code'),
    ('bridge_loopback', ['control_rate_hz:=-5.0'], 'control_rate_hz'),
]
_LOG_LINE = re.compile(r'\[(DEBUG|INFO)\] \[\d+\.\d+\] \[module_emulator\]: ')


@pytest.mark.parametrize('name, parameters, reason', BAD_PARAMETERS,
                         ids=[f'{n}-{p[-1]}' for n, p, _ in BAD_PARAMETERS])
def test_bad_parameter_at_start_gives_one_line_and_exit_2(ros_env, tmp_path, name, parameters,
                                                          reason):
    executable = EXECUTABLES[name]
    command = executable.command(str(tmp_path / 'bag'))
    command = command[:command.index('--ros-args')] if '--ros-args' in command else command
    command += ['--ros-args', *[x for p in parameters for x in ('-p', p)]]
    done = subprocess.run(command, env=ros_env, capture_output=True, text=True, timeout=60)
    lines = [line for line in done.stderr.splitlines() if line.strip()]
    if name == 'bridge_loopback':
        lines = [line for line in lines if not _LOG_LINE.match(line)]
    assert done.returncode == 2, done.stdout + done.stderr
    assert len(lines) == 1, done.stderr
    assert lines[0].startswith(f'{name}: ') and reason in lines[0], done.stderr
    assert 'Traceback' not in done.stdout + done.stderr
