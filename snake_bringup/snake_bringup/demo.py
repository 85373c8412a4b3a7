"""``start demo``: the sim stack with the recorder, the efficient gait for a while, then
the report of its bag and a table of the figures (the starter's module doc says more).
"""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

from snake_bringup import stacks
from snake_description.cli_types import nan_to_none

from .graph_watch import MONITOR_STATUS, SIM_STATUS, StackView, Watcher, enable_service, wait_until_up
from .supervisor import STOP, Child, StartError, check_alive, ros_environment, start_children, stop_children

DEFAULT_DEMO_DURATION_S = 20.0
DEFAULT_DEMO_ROOT = Path('demo_output')
PROGRESS_PERIOD_S = 0.5
DEMO_SIM_DIAGNOSTICS_HZ = 5.0
REPORT_TIMEOUT_S = 120.0
# Below this fraction of the asked real-time factor the demo says the sim ran slow.
RTF_NOTE_FRACTION = 0.9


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


# -- the command -------------------------------------------------------
def demo(options) -> int:
    root = stacks.install_root()
    run_dir = Path(options.output or DEFAULT_DEMO_ROOT / time.strftime('%Y%m%d-%H%M%S'))
    bag, report_dir, log_dir = run_dir / 'bag', run_dir / 'report', run_dir / 'logs'
    if bag.exists():
        print(f'start: error: {bag} exists; choose another --output', file=sys.stderr)
        return 2
    env = ros_environment(options.domain_id)
    try:
        values = dict(stacks.launch_argument(text) for text in options.arguments)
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
        # The gait moves only once the body follows its (straight) stream: the sim
        # tracking, so the gait's clock runs and its trajectories reach the sim.
        wait_until_up(watcher, children, (SIM_STATUS, MONITOR_STATUS), recorder,
                      [t for t in DEFAULT_TOPICS if t in (
                          interface.TRAJECTORY_TOPIC, interface.JOINT_STATES_TOPIC,
                          interface.ODOM_TOPIC, interface.DIAGNOSTICS_TOPIC)],
                      states={SIM_STATUS: 'tracking'})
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
