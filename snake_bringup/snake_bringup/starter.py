"""``start``: run a stack as separate processes without ``ros2 launch``, and the demo.

    start demo [--duration S] [--output DIR] [--domain-id N] [NAME:=VALUE ...]
    start sim|hardware [--domain-id N] [NAME:=VALUE ...]

For pip-only machines, where ``launch`` is not installable: it starts the same
executables with the same parameter files as ``sim.launch.py`` /
``hardware.launch.py`` (both read :mod:`snake_bringup.stacks`), each in a
session of its own with its output in a log file, DDS discovery on loopback
(``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``) and one ``ROS_DOMAIN_ID``
(``--domain-id``, else ``$ROS_DOMAIN_ID``, else 37). ``NAME:=VALUE`` are the
stack's launch arguments (``record:=true bag:=DIR``, ``channel:=vcan0``,
``loopback:=true``, ``params_file:=FILE``: a parameter file of your own over
every node's, e.g. lower rates for a slow machine), all checked before any
process starts (a bad one: one line, exit 2). Ctrl-C stops every process: SIGINT, then SIGTERM, then SIGKILL,
each after a grace period; so does the exit of any process (the bridge without
its bus, say): the stack ends with it, the reason printed, exit code 1.

``start demo`` runs the sim stack with the recorder, waits until every node is
up and the recorder records, enables the gait (the paper's efficient gait,
``gait.yaml``) and lets it crawl for ``--duration`` seconds (default 20) with a
progress bar (seconds of sim time: the stack runs on the sim's /clock, so a
machine too slow for real time takes longer, with the same physics; the sim
stack's launch arguments apply, e.g. ``surface:=paper_fig3``,
``real_time_factor:=2``); then it stops the processes, runs ``report`` on the bag and
prints a table of the figures (speed, average power, P_L/K_E, cost of
transport, tow efficiency, tracking error) and where the bag, the report and
the logs are: ``DIR/bag``, ``DIR/report``, ``DIR/logs`` (default
``DIR = demo_output/<date-time>``). ``--json`` prints the table as one JSON
object instead. Exit code 0 on success, 1 if a process failed, 2 for bad options.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from snake_bringup import stacks
from snake_description.cli_types import nan_to_none, positive_number

DEFAULT_DOMAIN_ID = 37
DEFAULT_DEMO_DURATION_S = 20.0
DEFAULT_DEMO_ROOT = Path('demo_output')
STARTUP_TIMEOUT_S = 60.0
STOP_GRACE_S = 10.0          # per escalation step
PROGRESS_PERIOD_S = 0.5
DEMO_SIM_DIAGNOSTICS_HZ = 5.0
REPORT_TIMEOUT_S = 120.0
SIM_STATUS = 'snake_sim: sim_node'
# Niceness added to processes that can fall behind without harm (they queue and
# catch up), so on a busy machine the sim/bridge and the gait get the CPU first.
NICE_INCREMENT = {stacks.RECORDER.name: 5, stacks.ENERGY_MONITOR.name: 5}
MONITOR_STATUS = 'snake_gait: energy_monitor'
# Below this fraction of the asked real-time factor the demo says the sim ran slow.
RTF_NOTE_FRACTION = 0.9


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


# -- processes ------------------------------------------------------------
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


def install_root() -> Path:
    """The colcon install directory holding snake_bringup."""
    from ament_index_python.packages import get_package_prefix
    prefix = Path(get_package_prefix(stacks.CONFIG_PACKAGE))
    return prefix.parent if prefix.name == stacks.CONFIG_PACKAGE else prefix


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


def enable_service(spec: stacks.NodeSpec) -> str:
    return '/' + spec.name + '/enable'


# -- watching the running stack ---------------------------------------------
@dataclasses.dataclass
class StackView:
    """What the starter learns from /diagnostics: the latest key values per status."""
    latest: dict = dataclasses.field(default_factory=dict)      # status name -> {key: str}
    sim_pace: list = dataclasses.field(default_factory=list)    # (wall s received, sim s)
    sim_time_s: float = math.nan                                # latest /clock, s

    def on_clock(self, msg) -> None:
        self.sim_time_s = msg.clock.sec + msg.clock.nanosec * 1e-9

    def on_diagnostics(self, msg) -> None:
        for status in msg.status:
            values = {kv.key: kv.value for kv in status.values}
            self.latest[status.name] = values
            if status.name == SIM_STATUS and 'sim_time_s' in values:
                self.sim_pace.append((time.monotonic(), _number(values['sim_time_s'])))

    def real_time_factor(self, since_wall_s: float = -math.inf) -> float:
        """Simulated s per wall s between the first sim status after ``since_wall_s``
        (time.monotonic()) and the last one."""
        pace = [p for p in self.sim_pace if p[0] >= since_wall_s]
        if len(pace) < 2 or pace[-1][0] <= pace[0][0]:
            return math.nan
        return (pace[-1][1] - pace[0][1]) / (pace[-1][0] - pace[0][0])

    def value(self, status: str, key: str) -> float:
        return _number(self.latest.get(status, {}).get(key))

    def progress_text(self) -> str:
        parts = []
        rtf, load = self.value(SIM_STATUS, 'real_time_factor'), self.value(SIM_STATUS, 'physics_load')
        if math.isfinite(rtf):
            parts.append(f'RTF {rtf:.2f} (load {100 * load:.0f} %)')
        speed, power = self.value(MONITOR_STATUS, 'speed'), self.value(MONITOR_STATUS, 'power_in')
        if math.isfinite(speed):
            parts.append(f'v {speed:.3f} m/s')
        if math.isfinite(power):
            parts.append(f'P_in {power:.2f} W')
        state = self.latest.get(SIM_STATUS, {}).get('state')
        if state:
            parts.append(state)
        return ', '.join(parts)


def _number(text) -> float:
    try:
        return float(text)
    except (TypeError, ValueError):
        return math.nan


class Watcher:
    """An rclpy node in the starter: reads /diagnostics, calls the gait's ~/enable."""

    def __init__(self, domain_id: int):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.signals import SignalHandlerOptions
        from rosgraph_msgs.msg import Clock

        from snake_description import interface
        self._rclpy = rclpy
        self.context = rclpy.Context()
        # Not rclpy's signal handler: the starter decides what stops (STOP).
        rclpy.init(context=self.context, domain_id=domain_id,
                   signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node('stack_starter', context=self.context)
        self.view = StackView()
        self.node.create_subscription(DiagnosticArray, interface.DIAGNOSTICS_TOPIC,
                                      self.view.on_diagnostics, 50)
        self.node.create_subscription(Clock, '/clock', self.view.on_clock, 10)
        from rclpy.executors import SingleThreadedExecutor
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while (remaining := end - time.monotonic()) > 0:
            self.executor.spin_once(timeout_sec=min(remaining, 0.1))

    def call_set_bool(self, service: str, value: bool, timeout_s: float) -> str:
        from std_srvs.srv import SetBool
        client = self.node.create_client(SetBool, service)
        try:
            deadline = time.monotonic() + timeout_s
            while not client.service_is_ready():
                if time.monotonic() > deadline:
                    raise StartError(f'service {service} did not appear within {timeout_s:g} s')
                self.spin_for(0.1)
            future = client.call_async(SetBool.Request(data=value))
            while not future.done():
                if time.monotonic() > deadline:
                    raise StartError(f'service {service} did not answer within {timeout_s:g} s')
                self.spin_for(0.05)
            return future.result().message
        finally:
            self.node.destroy_client(client)

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        self.context.try_shutdown()


def wait_until_up(watcher: Watcher, children: list[Child], statuses, recorder: Child | None,
                  topics, timeout_s: float = STARTUP_TIMEOUT_S) -> None:
    """Wait for each status on /diagnostics and, if recording, for the recorder's topics."""
    deadline = time.monotonic() + timeout_s
    while True:
        if STOP.signal_name:
            raise StartError(f'{STOP.signal_name} while starting')
        check_alive(children)
        missing = [s for s in statuses if s not in watcher.view.latest]
        if recorder is not None:
            log = recorder.log_text()
            missing += [f'recorder on {t}' for t in topics if f'record: recording {t} ' not in log]
        if not missing:
            return
        if time.monotonic() > deadline:
            raise StartError(f'not up after {timeout_s:g} s: {", ".join(missing)}')
        watcher.spin_for(0.2)


# -- the figures ----------------------------------------------------------
def running_segment(report: dict) -> dict | None:
    """The report's longest segment with the gait on and at least one whole period."""
    candidates = [s for s in report.get('segments', [])
                  if s.get('enabled') is not False and (s.get('periods_averaged') or 0) > 0]
    return max(candidates, key=lambda s: s.get('duration_s') or 0.0, default=None)


# The figures taken from the report's segment (P_L, K_E and P_L/K_E from the
# sim's energy integrals in the bag: None on hardware).
SEGMENT_FIGURES = ('speed', 'power_in', 'power_loss', 'kinetic_energy', 'loss_ratio',
                   'cost_of_transport', 'tow_efficiency', 'tracking_error_rms',
                   'tracking_error_percent')


def demo_summary(segment: dict | None, view: StackView, gait_started: float) -> dict:
    """The demo's figures: the report's segment (None: no whole period) and the sim's pace."""
    summary = {'gait': None, 'periods_averaged': 0, 'window_s': math.nan}
    summary.update(dict.fromkeys(SEGMENT_FIGURES))
    if segment is not None:
        summary.update({
            'gait': {k: segment.get(k) for k in ('alpha', 'beta', 'gamma', 'omega')},
            'periods_averaged': segment['periods_averaged'], 'window_s': segment['duration_s']})
        summary.update({k: segment.get(k) for k in SEGMENT_FIGURES})
    summary['real_time_factor'] = view.real_time_factor(gait_started)
    summary['physics_load'] = view.value(SIM_STATUS, 'physics_load')
    summary['real_time_factor_target'] = view.value(SIM_STATUS, 'real_time_factor_target')
    summary['overruns'] = view.value(SIM_STATUS, 'overruns')
    summary['behind_target_s'] = view.value(SIM_STATUS, 'behind_target_s')
    sim = view.latest.get(SIM_STATUS, {})
    summary['surface'] = {k: sim.get(k) for k in ('surface', 'friction', 'c_t', 'c_n')}
    return summary


TABLE_ROWS = (  # (summary key, label, unit, format)
    ('speed', 'speed (COM)', 'm/s', '{:.4f}'),
    ('power_in', 'average power P_in', 'W', '{:.3f}'),
    ('loss_ratio', 'P_L/K_E', '1/s', '{:.2f}'),
    ('cost_of_transport', 'cost of transport', '', '{:.3f}'),
    ('tow_efficiency', 'tow efficiency', '', '{:.4f}'),
    ('tracking_error_rms', 'tracking error (RMS)', 'rad', '{:.4f}'),
    ('tracking_error_percent', 'tracking error', '% of 2*alpha', '{:.2f}'),
)


def format_summary(summary: dict, duration_s: float) -> str:
    gait, surface = summary.get('gait'), summary['surface']
    lines = []
    if gait:
        lines.append(f'{duration_s:g} s of the gait alpha {gait["alpha"]:g} rad, beta '
                     f'{gait["beta"]:g} rad, gamma {gait["gamma"]:g} rad, omega '
                     f'{gait["omega"]:g} rad/s on {surface["surface"]} ({surface["friction"]}, '
                     f'C_T {surface["c_t"]}, C_N {surface["c_n"]} 1/s)')
        lines.append(f'averaged over {summary["periods_averaged"]} whole gait periods '
                     f'({summary["window_s"]:.2f} s) after skipping 2')
    else:
        lines.append('no segment with a whole gait period after the 2 skipped: run longer')
    for key, label, unit, fmt in TABLE_ROWS:
        value = summary.get(key)
        text = '-' if value is None or not math.isfinite(value) else fmt.format(value)
        lines.append(f'  {label:<22} {text:>10} {unit}')
    target = summary.get('real_time_factor_target')
    lines.append(f'  {"real-time factor":<22} {summary["real_time_factor"]:>10.3f} '
                 f'(asked {target:g}; over the run; physics load '
                 f'{100 * summary["physics_load"]:.0f} % of a core)')
    if summary['real_time_factor'] < RTF_NOTE_FRACTION * target:
        lines.append(f'note: the sim ran slower than asked (this machine could not keep up, '
                     f'load average {os.getloadavg()[0]:.1f}); every node runs on its /clock, '
                     f'so the figures are those of the asked gait, the run just took longer')
    return '\n'.join(lines)


def run_report(bag: Path, output: Path, env: dict, root: Path) -> dict:
    report_exe = stacks.package_prefix('snake_energy', root) / 'lib' / 'snake_energy' / 'report'
    done = subprocess.run([str(report_exe), str(bag), '--output', str(output), '--json'],
                          env=env, capture_output=True, text=True, timeout=REPORT_TIMEOUT_S)
    if done.returncode != 0:
        raise StartError(f'report failed (exit {done.returncode}): {done.stderr.strip()}')
    return json.loads(done.stdout)


# -- commands -------------------------------------------------------------
def demo(options) -> int:
    root = install_root()
    run_dir = Path(options.output or DEFAULT_DEMO_ROOT / time.strftime('%Y%m%d-%H%M%S'))
    bag, report_dir, log_dir = run_dir / 'bag', run_dir / 'report', run_dir / 'logs'
    if bag.exists():
        print(f'start: error: {bag} exists; choose another --output', file=sys.stderr)
        return 2
    env = ros_environment(options.domain_id)
    try:
        values = dict(_launch_argument(text) for text in options.arguments)
        if {'record', 'bag'} & set(values):
            raise ValueError('the demo records to --output DIR/bag: no record:= or bag:=')
        commands = stacks.stack_command_lines('sim', root, record=True, bag=str(bag), **values)
    except ValueError as error:
        print(f'start: error: {error}', file=sys.stderr)
        return 2
    # The gait waits for ~/enable, which comes once the recorder records; the
    # sim's energy integrals go to the bag 5 times a second, so the report's
    # P_L/K_E interpolates them over 0.2 s at the window ends, not 1 s.
    extra = {'gait_node': ['-p', 'autostart:=false'],
             'sim_node': ['-p', f'diagnostics_rate_hz:={DEMO_SIM_DIAGNOSTICS_HZ}']}
    commands = [(spec, argv + extra.get(spec.executable, [])) for spec, argv in commands]
    from snake_description import interface
    from snake_energy.record import DEFAULT_TOPICS
    gait = next(spec for spec, _ in commands if spec.executable == 'gait_node')
    print(f'demo: starting {", ".join(spec.name for spec, _ in commands)} '
          f'(ROS_DOMAIN_ID {env["ROS_DOMAIN_ID"]}, logs in {log_dir})', flush=True)
    children = start_children(commands, env, log_dir)
    recorder = next(c for c in children if c.name == stacks.RECORDER.name)
    watcher = None
    try:
        watcher = Watcher(int(env['ROS_DOMAIN_ID']))
        wait_until_up(watcher, children, (SIM_STATUS, MONITOR_STATUS), recorder,
                      [t for t in DEFAULT_TOPICS if t in (
                          interface.TRAJECTORY_TOPIC, interface.JOINT_STATES_TOPIC,
                          interface.ODOM_TOPIC, interface.DIAGNOSTICS_TOPIC)])
        answer = watcher.call_set_bool(enable_service(gait), True, 10.0)
        gait_started = time.monotonic()
        print(f'demo: all nodes up, recording; {answer}', flush=True)
        _show_progress(watcher, children, options.duration)
    except StartError as error:
        print(f'demo: error: {error}', file=sys.stderr)
        return 1
    finally:   # whatever happened, no process outlives the starter
        codes = stop_children(children)
        if watcher is not None:
            watcher.close()
    interrupted = STOP.signal_name is not None
    failed = [c.name for c in children if not c.clean_exit]
    if failed:
        print(f'demo: warning: not a clean exit: '
              f'{", ".join(f"{n} ({codes[n]})" for n in failed)}; see {log_dir}', file=sys.stderr)
    print('demo: ' + recorder.log_tail(1), flush=True)
    try:
        report = run_report(bag, report_dir, env, root)
    except (StartError, subprocess.TimeoutExpired, json.JSONDecodeError) as error:
        print(f'demo: error: {error}', file=sys.stderr)
        return 1
    summary = demo_summary(running_segment(report), watcher.view, gait_started)
    summary.update(bag=str(bag), report=str(report_dir), logs=str(log_dir),
                   interrupted=interrupted)
    if options.json:
        print(json.dumps(nan_to_none(summary), allow_nan=False))
    else:
        print(format_summary(summary, options.duration))
        print(f'bag:    {bag}\nreport: {report_dir} (report.json, segments.csv, *.png)\n'
              f'logs:   {log_dir}')
    return 1 if failed else 0


def _show_progress(watcher: Watcher, children: list[Child], duration_s: float) -> None:
    """Run for ``duration_s`` seconds of sim time (or until Ctrl-C) with a progress bar."""
    from tqdm import tqdm
    view = watcher.view
    while not math.isfinite(view.sim_time_s):     # /clock comes with the sim's states
        check_alive(children)
        watcher.spin_for(0.1)
    started = view.sim_time_s
    with tqdm(total=duration_s, unit='s', ncols=100, mininterval=PROGRESS_PERIOD_S,
              bar_format='{l_bar}{bar}| {n:.0f}/{total:.0f} s (sim) {postfix}') as bar:
        while view.sim_time_s - started < duration_s and not STOP.signal_name:
            check_alive(children)
            watcher.spin_for(0.1)
            bar.n = min(duration_s, view.sim_time_s - started)
            bar.set_postfix_str(view.progress_text(), refresh=False)


def run_stack(options) -> int:
    try:
        values = dict(_launch_argument(text) for text in options.arguments)
        commands = stacks.stack_command_lines(options.command, install_root(), **values)
    except ValueError as error:
        print(f'start: error: {error}', file=sys.stderr)
        return 2
    env = ros_environment(options.domain_id)
    log_dir = Path(options.logs or DEFAULT_DEMO_ROOT / 'logs' / time.strftime('%Y%m%d-%H%M%S'))
    children = start_children(commands, env, log_dir)
    print(f'start: {options.command} stack running ({", ".join(c.name for c in children)}; '
          f'ROS_DOMAIN_ID {env["ROS_DOMAIN_ID"]}; logs in {log_dir}); Ctrl-C stops it',
          flush=True)
    watcher = None
    code = 0
    try:
        watcher = Watcher(int(env['ROS_DOMAIN_ID']))
        last = 0.0
        while not STOP.signal_name:
            check_alive(children)
            watcher.spin_for(PROGRESS_PERIOD_S)
            if time.monotonic() - last > 5.0 and watcher.view.latest:
                last = time.monotonic()
                print(f'start: {watcher.view.progress_text()}', flush=True)
        print(f'start: {STOP.signal_name}: stopping', flush=True)
    except StartError as error:
        print(f'start: error: {error}', file=sys.stderr)
        code = 1
    finally:   # whatever happened, no process outlives the starter
        stop_children(children)
        if watcher is not None:
            watcher.close()
    unclean = [c.name for c in children if not c.clean_exit]
    if unclean:
        print(f'start: not a clean exit: {", ".join(unclean)}; see {log_dir}', file=sys.stderr)
    return code or (1 if unclean else 0)


def _launch_argument(text: str) -> tuple[str, str]:
    name, sep, value = text.partition(':=')
    if not sep or not name:
        raise ValueError(f'launch arguments look like NAME:=VALUE, got {text!r}')
    return name, value


def _domain_id(text: str) -> int:
    value = int(text)
    if not 0 <= value <= 232:
        raise argparse.ArgumentTypeError(f'ROS domain ids are 0..232, got {text!r}')
    return value


def parse_args(argv):
    parser = argparse.ArgumentParser(prog='start', description=__doc__.split('\n\n')[0])
    sub = parser.add_subparsers(dest='command', required=True)
    demo_parser = sub.add_parser('demo', help='run, record and report the efficient gait')
    demo_parser.add_argument('--duration', type=positive_number, default=DEFAULT_DEMO_DURATION_S,
                             metavar='S', help='seconds of gait, sim time (default: %(default)g)')
    demo_parser.add_argument('--output', metavar='DIR', default=None,
                             help='run directory for bag/, report/, logs/ '
                                  '(default: demo_output/<date-time>)')
    demo_parser.add_argument('--json', action='store_true', help='print the figures as JSON')
    demo_parser.add_argument('arguments', nargs='*', metavar='NAME:=VALUE',
                             help='launch arguments of the sim stack (surface, friction, '
                                  'real_time_factor)')
    for name in stacks.STACKS:
        stack_parser = sub.add_parser(name, help=f'run the {name} stack until Ctrl-C')
        stack_parser.add_argument('arguments', nargs='*', metavar='NAME:=VALUE',
                                  help='launch arguments of the stack')
        stack_parser.add_argument('--logs', metavar='DIR', default=None,
                                  help='log directory (default: demo_output/logs/<date-time>)')
    for p in sub.choices.values():
        p.add_argument('--domain-id', type=_domain_id, default=None,
                       help=f'ROS_DOMAIN_ID (default: $ROS_DOMAIN_ID, else {DEFAULT_DOMAIN_ID})')
    return parser.parse_args(argv)


def main(args=None) -> int:
    options = parse_args(sys.argv[1:] if args is None else args)
    STOP.install()
    return demo(options) if options.command == 'demo' else run_stack(options)


if __name__ == '__main__':
    sys.exit(main())
