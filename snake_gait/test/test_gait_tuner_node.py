"""``gait_tuner`` on the simulated stack, every node its own process.

sim_node (servo mode, paper_efficient, asked for 4x real time on its /clock),
gait_node (manual, the paper's gait at the omega for 0.05 m/s), energy_monitor and
gait_tuner. The tuner must lower the power needed at 0.05 m/s within a few trials
(the full convergence, 40 trials, is measured by snake_sim's
test_gait_tuner_on_the_sim.py on the same model and by this test with
TUNER_TRIALS=40), keep every published trajectory inside the joint limits, and stop
on an ERROR status (an e-stop) mid-run, leaving the gait node at the best gait.
"""
from __future__ import annotations

import os

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rcl_interfaces.srv import GetParameters
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import SetBool, Trigger
from trajectory_msgs.msg import JointTrajectory

from snake_description import interface
from snake_description.description import load_description
from snake_energy.bags.tuner_history import read_tuner_history
from snake_gait.tuner_node import DIAGNOSTIC_NAME, TRIAL_LAYOUT

ROBOT = load_description()
TRIALS = int(os.environ.get('TUNER_TRIALS', '6'))
# Through the CAN bridge the stack runs in real time: 2 trials in CI show the chain,
# HIL_TUNER_TRIALS=40 measures the convergence (about 15 min).
HIL_TRIALS = int(os.environ.get('HIL_TUNER_TRIALS', '2'))
START = {'alpha': 0.7, 'beta': 0.8, 'gamma': 0.0, 'omega': 1.856}   # 0.05 m/s, 0.32 W
OPTIMUM_POWER = 0.025551        # W, study optimize --speed 0.05 (servo mode, this model)
SIM_FIRST_TRIAL_COST = 0.2771   # W at 0.05 m/s, the tuner's first trial on the sim stack
SIM_TIME = {'use_sim_time': True}


def tuner_status(statuses):
    return statuses.get(DIAGNOSTIC_NAME, {})


def watch_statuses(ros_node) -> dict:
    """name -> {key: value} of the latest status of every /diagnostics publisher."""
    statuses = {}
    ros_node.create_subscription(
        DiagnosticArray, interface.DIAGNOSTICS_TOPIC,
        lambda msg: statuses.update({s.name: {kv.key: kv.value for kv in s.values}
                                     for s in msg.status}), 50)
    return statuses


def run_tuner(ros_node, tuner, statuses, histories, trials):
    """Enable the tuner, wait until it is done: (the trials as {column: array}, a
    predicate that asks ~/enable again and says whether it was accepted)."""
    answers = []

    def enable():
        answers.append(ros_node.call(SetBool, '/gait_tuner/enable', SetBool.Request(data=True)))
        return answers[-1].success
    tuner.wait_for_output(r'waiting for ~/enable', timeout=60)
    # The tuner starts once it has seen the gait node (status and parameter service).
    assert ros_node.spin_until(enable, 60), (answers[-1].message, tuner.output())
    assert ros_node.spin_until(lambda: tuner_status(statuses).get('state') == 'done',
                               300 + 60 * trials), (tuner_status(statuses), tuner.output())
    rows = np.array(histories[-1].data).reshape(-1, len(TRIAL_LAYOUT))
    assert len(rows) == trials
    return {name: rows[:, k] for k, name in enumerate(TRIAL_LAYOUT)}, enable


def assert_inside_the_joint_limits(trajectories):
    positions = np.array([p.positions for m in trajectories for p in m.points])
    velocities = np.array([p.velocities for m in trajectories for p in m.points])
    assert len(positions) > 100
    assert np.abs(positions).max() <= ROBOT.limits.position + 1e-9
    assert np.abs(velocities).max() <= ROBOT.limits.velocity + 1e-9


@pytest.mark.slow
def test_the_tuner_lowers_the_power_at_the_speed_and_stops_on_an_estop(launch_node, ros_node,
                                                                       tmp_path):
    launch_node('snake_sim', 'sim_node', params={'real_time_factor': 4.0, 'publish_clock': True,
                                                  'surface': 'paper_efficient'})
    launch_node('snake_gait', 'gait_node', params={**SIM_TIME, **START, 'horizon_s': 0.5,
                                                    'horizon_points': 26})
    launch_node('snake_energy', 'energy_monitor', params={**SIM_TIME, 'window_s': 12.0,
                                                          'publish_rate_hz': 4.0})
    tuner = launch_node('snake_gait', 'gait_tuner', params={
        **SIM_TIME, 'target_speed': 0.05, 'trials': TRIALS})
    trajectories = ros_node.collect(JointTrajectory, interface.TRAJECTORY_TOPIC, 50)
    histories = ros_node.collect(Float64MultiArray, interface.TUNER_HISTORY_TOPIC, 10)
    statuses = watch_statuses(ros_node)
    # The tuner's results as `record` keeps them for `study tuner-path`.
    recorder = launch_node('snake_energy', 'record', '--output', str(tmp_path / 'bag'),
                           '--topics', *interface.TUNER_TOPICS)
    column, enable = run_tuner(ros_node, tuner, statuses, histories, TRIALS)
    rows = np.array(histories[-1].data).reshape(-1, len(TRIAL_LAYOUT))
    best = float(tuner_status(statuses)['best_cost'])
    print(f'tuner on the sim stack, {TRIALS} trials: cost per trial '
          f'{np.round(column["cost"], 4).tolist()} W, best {best:.5f} W')
    assert best == pytest.approx(column['cost'].min())
    assert recorder.stop() == 0, recorder.output()
    recorded = read_tuner_history(tmp_path / 'bag')
    assert [[t[k] for k in TRIAL_LAYOUT] for t in recorded] == rows.tolist()
    # The paper's gait needs 0.32 W at 0.05 m/s; six trials already halve that.
    assert best < 0.5 * column['cost'][0], column['cost']
    assert np.all(np.abs(column['speed'] - 0.05) < 0.05), column['speed']

    # The tuner ended at its best gait: run it, and measure it as a trial is measured.
    best_gait = [float(tuner_status(statuses)[f'best_{k}']) for k in
                 ('alpha', 'beta', 'gamma', 'omega')]

    def running_best():
        gait = statuses.get('snake_gait: gait_node', {})
        return all(abs(float(gait.get(k, 'nan')) - v) < 1e-6
                   for k, v in zip(('alpha', 'beta', 'gamma', 'omega'), best_gait))
    assert ros_node.spin_until(running_best, 120), statuses.get('snake_gait: gait_node')
    reached = float(statuses['snake_gait: energy_monitor']['window_start_s'])
    # reached: the window then started at most window_s (12 s) before the gait arrived.
    settled = reached + 12.0 + 2 * 2 * np.pi / best_gait[3]      # then 2 periods settle
    assert ros_node.spin_until(lambda: float(statuses['snake_gait: energy_monitor'][
        'window_start_s']) > settled, 300)
    monitor = statuses['snake_gait: energy_monitor']
    power, speed = float(monitor['power_in']), float(monitor['speed'])
    print(f'tuned gait alpha {best_gait[0]:.4f} beta {best_gait[1]:.4f} omega '
          f'{best_gait[3]:.4f}: P_in {power:.5f} W at {speed:.5f} m/s '
          f'({power / OPTIMUM_POWER - 1:+.1%} of study optimize --speed 0.05)')
    assert speed == pytest.approx(0.05, rel=0.05 if TRIALS < 40 else 0.03)
    if TRIALS >= 40:
        assert power == pytest.approx(OPTIMUM_POWER, rel=0.05)

    # Every point the gait published stayed inside the joint limits.
    assert_inside_the_joint_limits(trajectories)

    # A second run from the tuned gait, stopped by an e-stop after its first trial.
    assert ros_node.call(Trigger, '/gait_tuner/reset', Trigger.Request()).success
    assert ros_node.spin_until(lambda: histories[-1].layout.dim[0].size == 0, 30)
    assert ros_node.spin_until(enable, 30)
    assert ros_node.spin_until(lambda: histories[-1].layout.dim[0].size == 1, 300), \
        tuner.output()
    estop = DiagnosticArray()
    estop.status = [DiagnosticStatus(level=DiagnosticStatus.ERROR, name='bridge_node: bridge',
                                     message='e-stop: operator')]
    publisher = ros_node.create_publisher(DiagnosticArray, interface.DIAGNOSTICS_TOPIC, 10)

    def stopped():
        # Repeated as the bridge repeats its status: the first may precede the match.
        publisher.publish(estop)
        return 'stopped: bridge_node: bridge: e-stop: operator' in tuner.output()
    assert ros_node.spin_until(stopped, 30), tuner.output()
    assert ros_node.spin_until(lambda: tuner_status(statuses).get('state') == 'stopped'
                               and 'best_alpha' in tuner_status(statuses), 30), statuses
    best_gait = [float(tuner_status(statuses)[f'best_{k}']) for k in
                 ('alpha', 'beta', 'gamma', 'omega')]
    answer = ros_node.call(GetParameters, '/gait_node/get_parameters', GetParameters.Request(
        names=['alpha', 'beta', 'gamma', 'omega']))
    assert [v.double_value for v in answer.values] == pytest.approx(best_gait, abs=1e-9)


@pytest.mark.slow
@pytest.mark.timeout(600 + 90 * HIL_TRIALS)
def test_the_same_tuner_through_the_can_bridge_and_the_hil_emulator(launch_node, ros_node):
    """bridge_loopback (bridge_node and module_emulator on a virtual CAN bus, the
    emulator's body the simulated snake on paper_efficient, its base_link on /odom as a
    lab's motion capture would give it), gait_node, energy_monitor and gait_tuner, all
    on the wall clock: the tuner reaches the gait node through its parameters and
    measures through the bridge's joint states, as on the robot. On the wall clock (a
    robot's) the tuner used to wait for ever: it compared the monitor's window start,
    counted from the monitor's first message, with the gait node's status stamps."""
    launch_node('snake_hw_bridge', 'bridge_loopback', params={
        'body_model': 'dynamics', 'surface': 'paper_efficient', 'publish_odom': True,
        'feedback_timeout_cycles': 200, 'status_timeout_s': 5.0, 'watchdog_timeout_s': 2.0})
    launch_node('snake_gait', 'gait_node', params={**START, 'horizon_s': 0.5,
                                                    'horizon_points': 26})
    launch_node('snake_energy', 'energy_monitor', params={'window_s': 12.0})
    tuner = launch_node('snake_gait', 'gait_tuner', params={'target_speed': 0.05,
                                                            'trials': HIL_TRIALS})
    trajectories = ros_node.collect(JointTrajectory, interface.TRAJECTORY_TOPIC, 50)
    histories = ros_node.collect(Float64MultiArray, interface.TUNER_HISTORY_TOPIC, 10)
    statuses = watch_statuses(ros_node)
    column, _ = run_tuner(ros_node, tuner, statuses, histories, HIL_TRIALS)
    best = float(tuner_status(statuses)['best_cost'])
    print(f'tuner through the CAN bridge (HIL), {HIL_TRIALS} trials: cost per trial '
          f'{np.round(column["cost"], 4).tolist()} W, speed '
          f'{np.round(column["speed"], 4).tolist()} m/s; best {best:.5f} W '
          f'({best / OPTIMUM_POWER - 1:+.1%} of study optimize --speed 0.05); best gait '
          f'{[tuner_status(statuses)[f"best_{k}"] for k in ("alpha", "beta", "omega")]}')
    # The first trial (a fixed perturbation of the start gait) costs 0.2771 W on the
    # simulator (the sim-stack test above). Through the bridge it measured 0.011 W, and
    # negative in loaded runs, while FEEDBACK carried the torque at the SYNC instant
    # (README, power through the CAN bridge).
    assert column['cost'][0] == pytest.approx(SIM_FIRST_TRIAL_COST, rel=0.10), column['cost']
    # The first trial is a perturbation of the start gait, which reaches 0.05 m/s.
    assert np.all(np.abs(column['speed'] - 0.05) < 0.05), column['speed']
    assert best == pytest.approx(column['cost'].min())
    if HIL_TRIALS >= 40:
        assert best == pytest.approx(OPTIMUM_POWER, rel=0.10)
    assert_inside_the_joint_limits(trajectories)
