"""The whole simulated stack: ``start demo`` against the dynamics core run offline.

``start demo --duration 10`` runs gait node, sim node, energy monitor and
recorder as separate processes, then the report. The test checks the bag
(topics, rates, names, stamps) and compares the printed figures with the
dynamics core driven offline by the same gait generator (snake_gait's
GaitGenerator with the gait node's settings, started at the moment the bag's
trajectories leave the straight pose), averaged over the same window.

Tolerances (live vs offline): speed 3 %; P_in, cost of transport, P_L and
P_L/K_E 10 %; tow efficiency 15 %. The demo's figures must be the report's
(P_L, K_E from the sim's energy integrals recorded in the bag). What differs
live: the reference arrives as 50 Hz trajectories of 20 ms points (linear
interpolation). The stack runs on the sim's /clock, so the machine's speed
does not enter: nothing here bounds the real-time factor or wall time, and
the same demo run again with the sim starved (asked for twice real time
while busy processes take most of the CPU, so it runs slower than asked)
must give the same figures within 2 %. A failed comparison lists the times the sim ran out of trajectory and
held its pose in the averaging window (state ``ended`` or ``stale``).
"""
import contextlib
import json
import os
import pathlib
import signal
import subprocess
import sys

import numpy as np
import pytest

from snake_description import interface
from snake_description.description import load_description
from snake_energy.core.energy import energy_figures
from snake_gait.core import PAPER_EFFICIENT_GAIT, GaitGenerator

DURATION_S = 10.0
ROBOT = load_description()
START = (pathlib.Path(__file__).resolve().parents[1] / 'ros2_ws' / 'install' / 'snake_bringup'
         / 'lib' / 'snake_bringup' / 'start')


def run_demo(ros_env, output, *arguments, timeout_s=300):
    command = [str(START), 'demo', '--duration',
               str(DURATION_S), '--output', str(output), '--json', *arguments]
    done = subprocess.run(command, env=ros_env, capture_output=True, text=True,
                          timeout=timeout_s)
    assert done.returncode == 0, f'demo failed ({done.returncode}):\n{done.stdout}\n{done.stderr}'
    return json.loads(done.stdout.strip().splitlines()[-1]), done.stdout


def read_bag(path):
    from snake_energy.bags.reader import BagReader
    messages = {}
    with BagReader(path) as bag:
        storage, topics = bag.storage, bag.topics
        for raw in bag.raw_messages():
            messages.setdefault(raw.topic, []).append(bag.decode(raw))
    return storage, topics, messages


def stamp_s(msg):
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


def offline_crawl(duration_s):
    """The dynamics core driven by the gait generator from t = 0; 100 Hz records."""
    from snake_sim.core import SnakeStepper
    stepper = SnakeStepper(ROBOT, ROBOT.surface(), dt=1e-3)
    generator = GaitGenerator(ROBOT.n_joints, PAPER_EFFICIENT_GAIT,
                              position_limit=ROBOT.limits.position,
                              amplitude_rate=ROBOT.gait.amplitude_rate, omega_rate=2.0,
                              ramp_time=ROBOT.gait.ramp_time)
    generator.enable(True)
    rows = []
    for k in range(int(round(duration_s / 1e-3))):
        generator.step(1e-3)
        sample = generator.sample([0.0])
        stepper.step(sample.q[0], sample.dq[0])
        if (k + 1) % 10 == 0:
            s = stepper.state
            rows.append((s.t, s.joint_positions, s.joint_velocities, s.joint_efforts,
                         s.com_position, s.heading, s.power_loss, s.kinetic_energy, sample.q[0]))
    return [np.array([r[i] for r in rows]) for i in range(9)]


@pytest.mark.slow
def test_demo_records_the_stack_and_reports_what_the_dynamics_core_predicts(ros_env, tmp_path):
    summary, stdout = run_demo(ros_env, tmp_path / 'run')
    bag_path = tmp_path / 'run' / 'bag'
    assert summary['bag'] == str(bag_path)
    report = json.loads((tmp_path / 'run' / 'report' / 'report.json').read_text())
    for name in ('power_png', 'joint_angles_png', 'com_path_png'):
        assert (tmp_path / 'run' / 'report' / report['files'][name].split('/')[-1]).is_file()

    # The bag: every interface topic, at its rate, with the description's names.
    storage, topics, messages = read_bag(bag_path)
    assert storage == 'mcap'
    expected = {interface.JOINT_STATES_TOPIC: ('sensor_msgs/msg/JointState', 100.0),
                interface.ODOM_TOPIC: ('nav_msgs/msg/Odometry', 100.0)}
    for topic, (msgtype, rate_hz) in expected.items():   # per second of sim time
        assert topics[topic].msgtype == msgtype
        assert topics[topic].message_count >= 0.9 * rate_hz * DURATION_S, topic
    # The gait ticks on sim time; late on a busy machine it skips ticks, but its
    # trajectories (0.5 s each) leave no gap: the sim waits for the next one.
    assert topics[interface.TRAJECTORY_TOPIC].msgtype == 'trajectory_msgs/msg/JointTrajectory'
    trajectory_stamps = [stamp_s(m) for m in messages[interface.TRAJECTORY_TOPIC]]
    assert np.max(np.diff(trajectory_stamps)) <= 0.5 + 1e-6, 'a gap in the gait\'s reference'
    states = messages[interface.JOINT_STATES_TOPIC]
    assert all(list(m.name) == list(ROBOT.joint_names) for m in states)
    t_states = np.array([stamp_s(m) for m in states])
    assert np.all(np.diff(t_states) > 0)
    assert np.median(np.diff(t_states)) == pytest.approx(0.01, rel=1e-3)
    statuses = {s.name for m in messages[interface.DIAGNOSTICS_TOPIC] for s in m.status}
    assert {'snake_sim: sim_node', 'snake_gait: energy_monitor'} <= statuses
    assert summary['real_time_factor_target'] == 1.0 and summary['real_time_factor'] > 0

    # When the gait left the straight pose, on the joint-state clock.
    trajectories = messages[interface.TRAJECTORY_TOPIC]
    gait_start = next(stamp_s(m) for m in trajectories
                      if np.max(np.abs(m.points[0].positions)) > 0.0)
    segment = next(s for s in report['segments'] if s['enabled'] and s['periods_averaged'])
    assert segment['periods_averaged'] == summary['periods_averaged'] >= 2
    window_start = report['start_time_ns'] * 1e-9 + segment['window_start_s'] - gait_start
    window_end = window_start + segment['duration_s']
    # A sim that ran out of trajectory in the window (the gait's messages reached it late:
    # a machine too busy) held its pose while the reference moved on: a failure says so.
    held = [(round(stamp_s(m) - gait_start, 2), state) for m in messages[interface.DIAGNOSTICS_TOPIC]
            for status in m.status if status.name == 'snake_sim: sim_node'
            and window_start <= stamp_s(m) - gait_start <= window_end
            and (state := {kv.key: kv.value for kv in status.values}['state']) != 'tracking']
    context = (f'sim not tracking in the window (s after the gait start, state): {held or "never"}; '
               f'load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores\n{stdout}')

    t, q, dq, tau, com, heading, power_loss, kinetic, q_ref = offline_crawl(window_end + 0.05)
    # The start (issue 12): from the gait's first move to the averaging window, P_in is
    # what the ramp from straight explains, the dynamics core driven offline by the same
    # ramp, and nothing before the gait moves. Measured: peak 2.533 W live, 2.532 W
    # offline (steady 0.85 W); the sim once held its joints at 0 for 0.3-0.5 s after the
    # reference moved, then jumped to catch up (20-25 W).
    live_t = t_states - gait_start
    live_power = np.array([np.dot(m.effort, m.velocity) for m in states])
    ramp, offline_ramp = live_t <= window_start, t <= window_start
    offline_power = np.sum(tau * dq, axis=1)
    print(f'start: P_in peak {live_power[ramp].max():.3f} W live, '
          f'{offline_power[offline_ramp].max():.3f} W offline')
    assert np.abs(live_power[live_t < 0.0]).max(initial=0.0) < 1e-3, 'P_in before the gait moved'
    assert live_power[ramp].max() == pytest.approx(offline_power[offline_ramp].max(), rel=0.05), \
        f'the start\'s P_in peak is not the ramp\'s: {live_power[ramp].max():.3f} W live vs ' \
        f'{offline_power[offline_ramp].max():.3f} W offline; {context}'
    assert live_power[ramp].min() >= offline_power[offline_ramp].min() - 0.05, context
    keep = t >= window_start - 0.005
    offline = energy_figures(t[keep], dq[keep], tau[keep], period_s=PAPER_EFFICIENT_GAIT.period,
                             skip_periods=0, com_t=t[keep], com_xy=com[keep],
                             com_heading=heading[keep], total_mass=ROBOT.total_mass,
                             c_t=ROBOT.surface().c_t, joint_positions=q[keep],
                             joint_reference=q_ref[keep],
                             joint_amplitude=2 * PAPER_EFFICIENT_GAIT.alpha)
    assert offline.periods_averaged == segment['periods_averaged']
    inside = keep & (t <= offline.window_end_s + 1e-9)
    offline_power_loss = np.trapezoid(power_loss[inside], t[inside]) / offline.duration_s
    offline_kinetic = np.trapezoid(kinetic[inside], t[inside]) / offline.duration_s

    # The demo's figures are the report's segment, P_L/K_E included (from the bag).
    for key in ('speed', 'power_in', 'power_loss', 'kinetic_energy', 'loss_ratio',
                'tracking_error_percent'):
        assert summary[key] == segment[key], key
    comparisons = {'speed': (offline.speed, 0.03), 'power_in': (offline.power_in, 0.10),
                   'cost_of_transport': (offline.cost_of_transport, 0.10),
                   'tow_efficiency': (offline.tow_efficiency, 0.15),
                   'power_loss': (offline_power_loss, 0.10),
                   'loss_ratio': (offline_power_loss / offline_kinetic, 0.10)}
    for key, (expected_value, tolerance) in comparisons.items():
        assert summary[key] == pytest.approx(expected_value, rel=tolerance), \
            f'{key}: demo {summary[key]} vs offline {expected_value}; {context}'
    assert summary['tracking_error_percent'] < 3.0, context
    assert offline.tracking_error_percent < 3.0

    # The same demo with the sim starved: asked for twice real time while busy
    # processes take most of the CPU, it runs slower than asked; same figures.
    with cpu_hogs(2 * os.cpu_count()):
        starved, starved_stdout = run_demo(ros_env, tmp_path / 'starved',
                                           'real_time_factor:=2', timeout_s=900)
    assert starved['real_time_factor'] < 0.9 * 2, (
        f'the sim kept the asked pace (RTF {starved["real_time_factor"]:.2f} of 2): not '
        f'starved, the comparison below shows nothing')
    # Whole-period averages of the steady gait; the stop takes wall time while the sim
    # runs on, so a run may hold one period more than the other.
    assert starved['periods_averaged'] >= 2, starved_stdout
    # Every figure within 2 % (measured: 3e-4 at most; P_in 3e-7). P_in comes from the
    # 100 Hz joint states: before the sim's trajectory buffer took a step at a trajectory's
    # last point as that point (SAME_INSTANT_S), a starved run could catch one sample of
    # a -30 W torque spike there (P_in off by up to 8 %).
    tolerances = {'speed': 0.02, 'power_loss': 0.02, 'loss_ratio': 0.02, 'power_in': 0.02,
                  'cost_of_transport': 0.02, 'tow_efficiency': 0.02}
    # The README's figures (pytest -s): starved / unloaded - 1 per figure.
    print('starved vs unloaded:', {key: f'{starved[key] / summary[key] - 1.0:+.1e}'
                                   for key in tolerances if starved[key] and summary[key]})
    for key, tolerance in tolerances.items():
        assert starved[key] == pytest.approx(summary[key], rel=tolerance), (
            f'{key}: starved (RTF {starved["real_time_factor"]:.2f}, '
            f'{starved["periods_averaged"]} periods) {starved[key]} vs unloaded (RTF '
            f'{summary["real_time_factor"]:.2f}, {summary["periods_averaged"]} periods) '
            f'{summary[key]}\n{starved_stdout}')
    assert starved['tracking_error_percent'] < 3.0, starved_stdout


@contextlib.contextmanager
def cpu_hogs(count):
    """``count`` busy processes at the sim's priority for the duration of the block."""
    hogs = [subprocess.Popen([sys.executable, '-c', 'while True: pass'],
                             start_new_session=True) for _ in range(count)]
    try:
        yield
    finally:
        for hog in hogs:
            os.killpg(hog.pid, signal.SIGKILL)
            hog.wait()
