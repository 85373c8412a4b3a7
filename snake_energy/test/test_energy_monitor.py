"""The energy figures and the energy_monitor node against the dynamics core's own accounting.

The dynamics core (snake_sim's SnakeStepper, servo mode, 1 kHz) crawls the
paper's efficient gait from rest; its per-step ``power_in`` is the exact
reference. The monitor sees only what a robot publishes: joint states (and
odometry) at 100 Hz, as sim_node publishes them: positions at the instant, velocities
and efforts averaged over the 10 steps since the previous message. Tolerances: 2e-3
relative for the 100 Hz work rule (mean effort times displacement per interval)
against the 1 kHz per-step mean (0.08 % measured); 1 % against the energy balance P_L + dK_E/T, which
the fixed-step integrator closes to ~0.2 %.
"""

import dataclasses

import numpy as np
import pytest

import snake_sim.core as sim_core
from snake_description import interface
from snake_description.description import load_description
from snake_energy.core.energy import detect_period, energy_figures
from snake_gait.core import PAPER_EFFICIENT_GAIT, serpenoid

ROBOT = load_description()
GAIT = PAPER_EFFICIENT_GAIT
PERIOD = GAIT.period
DT = 1e-3
PUBLISH_EVERY = 10   # 100 Hz of joint states, as sim_node publishes
# Published figures compared with the core's own on the same stream.
COMPARED = ('period_s', 'speed', 'arc_speed', 'heading_rate', 'cost_of_transport', 'tow_efficiency')


@pytest.fixture(scope='module')
def crawl():
    """Four periods from rest: exact per-step figures and the 100 Hz states."""
    stepper = sim_core.SnakeStepper(ROBOT, ROBOT.surface(), dt=DT)
    steps = int(round(4 * PERIOD / DT)) + 2 * PUBLISH_EVERY
    q_ref, dq_ref, _ = serpenoid(np.arange(steps) * DT, GAIT, ROBOT.n_joints)
    exact = np.empty((steps, 4))          # t, P_in, P_L, K_E after each step
    published = []
    for k in range(steps):
        stepper.step(q_ref[k], dq_ref[k])
        state = stepper.state
        exact[k] = (state.t, state.power_in, state.power_loss, state.kinetic_energy)
        if (k + 1) % PUBLISH_EVERY == 0:
            velocities, efforts = stepper.interval_means.take()
            published.append(dataclasses.replace(state, joint_velocities=velocities,
                                                 joint_efforts=efforts))
    return exact, published


def latest_monitor_values(diagnostics) -> dict:
    """The key-values of the newest energy monitor status among ``diagnostics``."""
    for msg in reversed(diagnostics):
        for status in msg.status:
            if status.name == 'snake_gait: energy_monitor':
                return {kv.key: kv.value for kv in status.values}
    return {}


def arrays(states):
    t = np.array([s.t for s in states])
    return (t, np.array([s.joint_positions for s in states]),
            np.array([s.joint_velocities for s in states]),
            np.array([s.joint_efforts for s in states]),
            np.array([s.com_position for s in states]), np.array([s.heading for s in states]))


def exact_means(exact, start, end):
    """Per-step means of P_in and P_L, and dK_E/T, over steps ending in (start, end]."""
    inside = (exact[:, 0] > start + 1e-9) & (exact[:, 0] <= end + 1e-9)
    first, last = np.flatnonzero(inside)[[0, -1]]
    d_kinetic = exact[last, 3] - exact[first - 1, 3]
    return exact[inside, 1].mean(), exact[inside, 2].mean(), d_kinetic / (end - start)


@pytest.mark.slow
def test_figures_from_joint_states_match_the_dynamics_core(crawl):
    exact, states = crawl
    t, q, dq, tau, com, heading = arrays(states)
    fig = energy_figures(t, dq, tau, period_s=PERIOD, com_t=t, com_xy=com, com_heading=heading,
                         total_mass=ROBOT.total_mass, c_t=ROBOT.surface().c_t, joint_positions=q)
    assert fig.periods_averaged == 2 and fig.window_start_s == pytest.approx(t[0] + 2 * PERIOD)
    power_in, power_loss, d_kinetic = exact_means(exact, fig.window_start_s, fig.window_end_s)
    # Mean effort times displacement misses the covariance of effort and velocity within
    # an interval (0.08 % here).
    assert fig.power_in == pytest.approx(power_in, rel=2e-3)
    assert fig.power_in == pytest.approx(power_loss + d_kinetic, rel=1e-2)
    assert fig.work_positive + fig.work_negative == pytest.approx(power_in * fig.duration_s,
                                                                  rel=2e-3)
    displacement = np.hypot(*(com[-1] - com[np.searchsorted(t, 2 * PERIOD - 1e-9)]))
    assert fig.speed == pytest.approx(displacement / (t[-1] - 2 * PERIOD), rel=2e-2)
    assert fig.speed > 0.05   # it crawls
    assert abs(fig.heading_rate) < 1e-3   # straight: gamma = 0


@pytest.mark.slow
def test_monitor_node_fed_recorded_joint_states(crawl, launch_node, ros_node):
    from diagnostic_msgs.msg import DiagnosticArray
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64

    from snake_sim import conversions

    exact, states = crawl
    steady = [s for s in states if s.t >= 2 * PERIOD - 1e-9]   # past the start-up transient
    monitor = launch_node('snake_energy', 'energy_monitor', params={'window_s': 100.0})
    monitor.wait_for_output('energy_monitor: window', timeout=30)
    diagnostics = ros_node.collect(DiagnosticArray, interface.DIAGNOSTICS_TOPIC)
    figure_msgs = {name: ros_node.collect(Float64, f'/energy_monitor/{name}')
                   for name in COMPARED + ('power_in',)}
    power_in_msgs = figure_msgs['power_in']
    echoes = ros_node.collect(Float64, '/energy_monitor/power_instant')
    joint_pub = ros_node.create_publisher(JointState, interface.JOINT_STATES_TOPIC, 100)
    odom_pub = ros_node.create_publisher(Odometry, interface.ODOM_TOPIC, 100)
    assert ros_node.wait_for_match(joint_pub, 20) and ros_node.wait_for_match(odom_pub, 20)

    clock = conversions.SimClock(1_700_000_000 * 10**9)

    def send(state):
        stamp = clock.stamp(state.t)
        odom_pub.publish(conversions.odometry(state, stamp))       # REP-105 base_link pose
        joint_pub.publish(conversions.joint_state(state, ROBOT.joint_names, stamp))

    # Best effort drops what is sent before both ends have matched: repeat the
    # first sample (the monitor ignores a repeated stamp) until it is counted.
    warm_up = ros_node.create_timer(0.05, lambda: send(steady[0]))
    assert ros_node.spin_until(lambda: latest_monitor_values(diagnostics).get('samples') == '1', 15)
    ros_node.destroy_timer(warm_up)
    # Lockstep: each joint state is echoed on ~/power_instant (its own sum tau*dphi) before
    # the next goes out, so a busy machine cannot overflow a best-effort queue; a sample
    # not echoed is sent again (the monitor ignores a repeated stamp).
    for state in steady[1:]:
        expected = float(np.dot(state.joint_velocities, state.joint_efforts))
        for _ in range(5):
            send(state)
            if ros_node.spin_until(lambda e=expected: echoes and echoes[-1].data == e, 2.0):
                break

    def monitor_values():
        return latest_monitor_values(diagnostics)
    assert ros_node.spin_until(lambda: monitor_values().get('samples') == str(len(steady)), 15), \
        f'monitor saw {monitor_values().get("samples")} of {len(steady)} joint states'
    seen = len(power_in_msgs)
    assert ros_node.spin_until(lambda: len(power_in_msgs) > seen, 5)
    values = latest_monitor_values(diagnostics)
    assert values['restarts'] == '0'

    t, q, dq, tau, com, heading = arrays(steady)
    period = detect_period(t, q)
    assert period == pytest.approx(PERIOD, rel=2e-3)
    # The monitor's figures, published as float64, are the core's on the same stream:
    # from the COM the simulator computed as much as from /odom's base_link pose.
    offline = energy_figures(t, dq, tau, period_s=period, skip_periods=0, com_t=t, com_xy=com,
                             com_heading=heading, total_mass=ROBOT.total_mass,
                             c_t=ROBOT.surface().c_t, gravity=ROBOT.gravity, joint_positions=q)
    assert power_in_msgs[-1].data == pytest.approx(offline.power_in, rel=1e-9)
    for key in COMPARED:
        assert figure_msgs[key][-1].data == pytest.approx(getattr(offline, key), rel=1e-6, abs=1e-9), key
    assert float(values['work_positive']) == pytest.approx(offline.work_positive, rel=1e-5)
    assert int(values['periods_averaged']) == offline.periods_averaged == 2
    power_in, _, _ = exact_means(exact, offline.window_start_s, offline.window_end_s)
    assert power_in_msgs[-1].data == pytest.approx(power_in, rel=1e-3)
    assert float(values['energy_total']) == pytest.approx(
        np.sum(tau[1:] * np.diff(q, axis=0)), rel=1e-5)      # effort times displacement


@pytest.mark.slow
def test_without_odom_the_speed_comes_from_the_model_odometry(crawl, launch_node, ros_node):
    """A robot without motion capture: the terrain estimator's /odom/model, a second
    behind the joint states; the figures end where its poses do, and say their source."""
    from diagnostic_msgs.msg import DiagnosticArray
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import JointState

    from snake_sim import conversions

    _, states = crawl
    launch_node('snake_energy', 'energy_monitor', params={'window_s': 100.0,
                                                          'publish_rate_hz': 5.0})
    diagnostics = ros_node.collect(DiagnosticArray, interface.DIAGNOSTICS_TOPIC)
    joint_pub = ros_node.create_publisher(JointState, interface.JOINT_STATES_TOPIC, 100)
    model_pub = ros_node.create_publisher(Odometry, interface.MODEL_ODOM_TOPIC, 100)
    assert ros_node.wait_for_match(joint_pub, 20) and ros_node.wait_for_match(model_pub, 20)
    clock = conversions.SimClock(1_700_000_000 * 10**9)
    lag = 100                                   # samples: 1 s at 100 Hz
    for k, state in enumerate(states):
        joint_pub.publish(conversions.joint_state(state, ROBOT.joint_names,
                                                  clock.stamp(state.t)))
        if k >= lag:
            model_pub.publish(conversions.odometry(states[k - lag],
                                                   clock.stamp(states[k - lag].t)))
        ros_node.spin_until(lambda: False, 0.002)       # paced: best effort keeps up

    assert ros_node.spin_until(lambda: latest_monitor_values(diagnostics).get('speed_source')
                               == interface.MODEL_ODOM_TOPIC, 20), latest_monitor_values(diagnostics)
    values = latest_monitor_values(diagnostics)
    # whole periods that end at the last pose, 1 s before the last joint state
    last_pose_s = states[-1 - lag].t - states[0].t
    assert float(values['window_start_s']) + float(values['duration_s']) <= last_pose_s + 0.02
    t, q, dq, tau, _, _ = arrays(states[:-lag])
    base = np.array([s.base_pose for s in states[:-lag]])
    offline = energy_figures(t, dq, tau, period_s=float(values['period_s']), skip_periods=0,
                             base_t=t, base_pose=base, joint_positions=q,
                             link_length=ROBOT.link.length)
    assert float(values['speed']) == pytest.approx(offline.speed, rel=0.02)
    assert offline.speed > 0.05
