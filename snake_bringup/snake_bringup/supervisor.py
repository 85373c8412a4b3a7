"""The starter's process supervisor (ROS-free): each node a child process in a session
of its own with its output in a log file, stopped SIGINT -> SIGTERM -> SIGKILL with a
grace period each, and a stop request set by the starter's own SIGINT/SIGTERM.
"""
from __future__ import annotations

import os
import signal
import subprocess
from pathlib import Path

from snake_bringup import stacks

DEFAULT_DOMAIN_ID = 37
STOP_GRACE_S = 10.0          # per escalation step
# Niceness added to processes that can fall behind without harm (they queue and
# catch up), so on a busy machine the sim/bridge and the gait get the CPU first.
NICE_INCREMENT = {stacks.RECORDER.name: 5, stacks.ENERGY_MONITOR.name: 5}


class StartError(RuntimeError):
    """The stack could not be started or did not come up; the message says which part."""


class StopRequest:
    """Set by SIGINT/SIGTERM; the starter's loops poll it (never an exception raised
    asynchronously, which could land inside rclpy's message conversion)."""

    def __init__(self):
        self.signal_name: str | None = None

    def __call__(self, signum, _frame):
        self.signal_name = self.signal_name or signal.Signals(signum).name

    def install(self) -> StopRequest:
        signal.signal(signal.SIGINT, self)
        signal.signal(signal.SIGTERM, self)
        return self


STOP = StopRequest()


class Child:
    """One node process, in its own session (Ctrl-C reaches only the starter),
    with stdout and stderr in ``log_path``."""

    def __init__(self, name: str, argv: list[str], env: dict, log_path: Path):
        self.name, self.argv, self.log_path = name, argv, log_path
        self._log = open(log_path, 'w')
        self.proc = subprocess.Popen(argv, env=env, stdout=self._log, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, start_new_session=True)
        if NICE_INCREMENT.get(name):
            os.setpriority(os.PRIO_PROCESS, self.proc.pid,
                           os.getpriority(os.PRIO_PROCESS, 0) + NICE_INCREMENT[name])
        self.signals_sent: list[str] = []

    def log_text(self) -> str:
        return self.log_path.read_text(errors='replace')

    def log_tail(self, lines: int = 15) -> str:
        return '\n'.join(self.log_text().splitlines()[-lines:])

    def running(self) -> bool:
        return self.proc.poll() is None

    def stop(self, grace_s: float = STOP_GRACE_S) -> int:
        """SIGINT, then SIGTERM, then SIGKILL to the whole session; the exit code."""
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
            if not self.running():
                break
            self.signals_sent.append(sig.name)
            try:
                os.killpg(self.proc.pid, sig)
            except ProcessLookupError:
                break
            try:
                self.proc.wait(grace_s)
            except subprocess.TimeoutExpired:
                continue
        code = self.proc.wait()
        self._log.close()
        return code

    @property
    def clean_exit(self) -> bool:
        """Exited with 0 on the first signal, without escalation (every node's exit rule:
        snake_description.node_runner)."""
        code = self.proc.returncode
        return code == 0 and self.signals_sent[:1] != ['SIGKILL'] and len(self.signals_sent) <= 1


def ros_environment(domain_id: int | None) -> dict:
    env = dict(os.environ)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    if domain_id is not None:
        env['ROS_DOMAIN_ID'] = str(domain_id)
    env.setdefault('ROS_DOMAIN_ID', str(DEFAULT_DOMAIN_ID))
    env['PYTHONUNBUFFERED'] = '1'
    return env


def start_children(commands, env: dict, log_dir: Path) -> list[Child]:
    log_dir.mkdir(parents=True, exist_ok=True)
    return [Child(spec.name, argv, env, log_dir / f'{spec.name}.log') for spec, argv in commands]


def stop_children(children: list[Child]) -> dict:
    """Stop in reverse start order, the recorder last; {name: exit code}.

    The recorder records until the nodes whose topics it writes have stopped, so
    the bag holds everything they published (stopped first, it lost the demo's
    last /odom samples on a busy machine and the report had no speed)."""
    order = sorted(reversed(children), key=lambda child: child.name == stacks.RECORDER.name)
    return {child.name: child.stop() for child in order}


def check_alive(children: list[Child]) -> None:
    for child in children:
        if not child.running():
            raise StartError(f'{child.name} exited with code {child.proc.returncode}, and '
                             f'the stack ends with it; '
                             f'its log ({child.log_path}) ends:\n{child.log_tail()}')
