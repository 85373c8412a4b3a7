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
import sys
import time
from pathlib import Path

from snake_bringup import stacks
from snake_description.cli_types import positive_number

from .demo import DEFAULT_DEMO_DURATION_S, DEFAULT_DEMO_ROOT, PROGRESS_PERIOD_S, demo
from .graph_watch import Watcher
from .supervisor import (
    DEFAULT_DOMAIN_ID,
    STOP,
    StartError,
    check_alive,
    ros_environment,
    start_children,
    stop_children,
)


def run_stack(options) -> int:
    try:
        values = dict(stacks.launch_argument(text) for text in options.arguments)
        commands = stacks.stack_command_lines(options.command, stacks.install_root(), **values)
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
