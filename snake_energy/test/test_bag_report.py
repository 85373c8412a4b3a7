"""The bag report against synthetic bags with closed-form energy figures.

Fixture bags are written with rosbags (through BagWriter) in tmp_path, in
both storages, so no ROS graph is needed.  The synthetic robot: serpenoid
joint angles (phase-continuous omega change), efforts tau = D*dphi (so
P_in = D*sum dphi^2, whose whole-period mean is D*n*(2*alpha*omega)^2/2),
measured angles = reference + a constant offset (so the RMS tracking error is
that offset), COM moving at constant speed plus a lateral sway that cancels
over whole periods, and a sim status whose cumulative energy integrals grow at
a known rate per gait (friction power LOSS_FRACTION * P_in, kinetic energy
KINETIC_PER_OMEGA * omega), so P_L, K_E and P_L/K_E per segment are known.
"""
from __future__ import annotations

import csv
import json
import math
import subprocess
import sys

import numpy as np
import pytest

from snake_description import interface, load_description
from snake_energy.bags import BagError, BagReader, BagWriter
from snake_energy.bags.reader import TYPESTORE
from snake_energy.bags.report import analyse, default_output_dir
from snake_energy.bags.segments import segments_from_gait_status, segments_from_motion
from snake_energy.bags.series import GaitStatus, SimEnergyLedger
from snake_energy.report import main as report_main
from snake_gait.core import SerpenoidParams

N_JOINTS = 8
NAMES = [f'joint_{i + 1}' for i in range(N_JOINTS)]
ALPHA, BETA = 0.5, 0.8
DAMPING = 0.2          # N*m*s/rad: tau = DAMPING * dphi
OFFSET = 0.02          # rad, measured - reference
SPEED = 0.05           # m/s
SWAY = 0.01            # m, lateral COM sway amplitude
RATE_HZ = 100.0
SIM_C_T, SIM_MASS = 2.0, 4.0   # what the fixture's sim status reports (not the description's)
T0_NS = 1_700_000_000_000_000_000
LATENCY_NS = 2_000_000  # receive time = header stamp + 2 ms
LOSS_FRACTION = 0.9             # P_L / P_in of the fixture's sim
KINETIC_PER_OMEGA = 0.02        # J*s: K_E = KINETIC_PER_OMEGA * omega
types = TYPESTORE.types


def _time(ns):
    return types['builtin_interfaces/msg/Time'](sec=int(ns // 10**9), nanosec=int(ns % 10**9))


def _header(ns):
    return types['std_msgs/msg/Header'](stamp=_time(ns), frame_id='')


class GaitScript:
    """omega(t) piecewise constant; phase integrated so nothing jumps; on/off windows."""

    def __init__(self, changes, moving=(0.0, math.inf)):
        self.changes = changes    # [(t_s, omega)], first at t = 0
        self.moving = moving      # (start_s, end_s) of motion; still outside

    def omega(self, t):
        return np.select([t >= c for c, _ in reversed(self.changes)],
                         [w for _, w in reversed(self.changes)])

    def integral(self, t, rate):
        """Integral from 0 to t of rate(omega(t')) dt' (rate piecewise constant)."""
        total = np.zeros_like(t)
        for k, (start, omega) in enumerate(self.changes):
            end = self.changes[k + 1][0] if k + 1 < len(self.changes) else math.inf
            total += rate(omega) * np.clip(t - start, 0.0, end - start)
        return total

    def phase(self, t):
        return self.integral(t, lambda omega: omega)

    def joints(self, t):
        """(q_ref, dq) rad, rad/s (T, n): serpenoid while moving, zero when still."""
        on = ((t >= self.moving[0]) & (t < self.moving[1]))[:, None]
        angle = self.phase(t)[:, None] + BETA * np.arange(N_JOINTS)
        q = np.where(on, 2 * ALPHA * np.sin(angle), 0.0)
        dq = np.where(on, 2 * ALPHA * self.omega(t)[:, None] * np.cos(angle), 0.0)
        return q, dq


def write_bag(path, storage, script, duration_s, *, version=9, stamped=True,
              with_status=True, topics=('joint_states', 'odom', 'trajectory'), robot_lag_ns=0,
              robot_delay_ns=0):
    """A bag like the stack's: joint states and odom at 100 Hz, trajectory 25 Hz, status 1 Hz.

    robot_lag_ns: the joint-state and odom stamps trail the true (and the
    other topics') time by this much, like a sim whose clock started late.
    robot_delay_ns: joint states and odom arrive this much later than the
    other topics (stamps still true), like a sim running behind under load.
    """
    def stamp(ns):
        return ns if stamped else 0

    t = np.arange(0.0, duration_s, 1.0 / RATE_HZ)
    q_ref, dq = script.joints(t)
    ns = T0_NS + np.round(t * 1e9).astype(np.int64)
    with BagWriter(path, storage, version=version) as bag:
        for name, topic, msgtype in (
                ('joint_states', interface.JOINT_STATES_TOPIC, 'sensor_msgs/msg/JointState'),
                ('odom', interface.ODOM_TOPIC, 'nav_msgs/msg/Odometry'),
                ('trajectory', interface.TRAJECTORY_TOPIC,
                 'trajectory_msgs/msg/JointTrajectory'),
                ('status', interface.DIAGNOSTICS_TOPIC, 'diagnostic_msgs/msg/DiagnosticArray')):
            if name in topics or (name == 'status' and with_status):
                bag.add_topic(topic, msgtype)

        def put(topic, msg, at_ns, delay_ns=0):
            bag.write(topic, at_ns + LATENCY_NS + delay_ns,
                      TYPESTORE.serialize_cdr(msg, msg.__msgtype__))

        for k in range(len(t)):
            if 'joint_states' in topics:
                put(interface.JOINT_STATES_TOPIC, types['sensor_msgs/msg/JointState'](
                    header=_header(stamp(ns[k] - robot_lag_ns)), name=NAMES,
                    position=q_ref[k] + OFFSET,
                    velocity=dq[k], effort=DAMPING * dq[k]), ns[k], robot_delay_ns)
            if 'odom' in topics:
                put(interface.ODOM_TOPIC, _odometry(stamp(ns[k] - robot_lag_ns), t[k], script),
                    ns[k], robot_delay_ns)
            if 'trajectory' in topics and k % 4 == 0:
                put(interface.TRAJECTORY_TOPIC, _trajectory(stamp(ns[k]), t[k], script), ns[k])
            if with_status and k % int(RATE_HZ) == int(RATE_HZ) // 2:
                put(interface.DIAGNOSTICS_TOPIC, _status(stamp(ns[k]), t[k], script), ns[k])


def _odometry(stamp_ns, t, script):
    m = types
    sway = SWAY * math.sin(float(script.phase(np.array([t]))[0]))
    pose = m['geometry_msgs/msg/Pose'](
        position=m['geometry_msgs/msg/Point'](x=SPEED * t, y=sway, z=0.0),
        orientation=m['geometry_msgs/msg/Quaternion'](x=0.0, y=0.0, z=0.0, w=1.0))
    twist = m['geometry_msgs/msg/Twist'](linear=m['geometry_msgs/msg/Vector3'](x=SPEED, y=0.0, z=0.0),
                                         angular=m['geometry_msgs/msg/Vector3'](x=0.0, y=0.0, z=0.0))
    return m['nav_msgs/msg/Odometry'](
        header=_header(stamp_ns), child_frame_id='base_link',
        pose=m['geometry_msgs/msg/PoseWithCovariance'](pose=pose, covariance=np.zeros(36)),
        twist=m['geometry_msgs/msg/TwistWithCovariance'](twist=twist, covariance=np.zeros(36)))


def _trajectory(stamp_ns, t, script):
    """11 points over a 0.04 s horizon (dense, so interpolation error is negligible)."""
    offsets = np.linspace(0.0, 0.04, 11)
    q, _ = script.joints(t + offsets)
    empty = np.zeros(0)
    points = [types['trajectory_msgs/msg/JointTrajectoryPoint'](
        positions=q[j], velocities=empty, accelerations=empty, effort=empty,
        time_from_start=types['builtin_interfaces/msg/Duration'](
            sec=0, nanosec=int(round(offsets[j] * 1e9)))) for j in range(len(offsets))]
    return types['trajectory_msgs/msg/JointTrajectory'](
        header=_header(stamp_ns), joint_names=NAMES, points=points)


def _status(stamp_ns, t, script):
    kv = types['diagnostic_msgs/msg/KeyValue']
    on = script.moving[0] <= t < script.moving[1]
    values = {'state': 'running' if on else 'stopped', 'alpha': ALPHA, 'beta': BETA,
              'gamma': 0.0, 'omega': float(script.omega(np.array([t]))[0])}
    at = np.array([t])
    sim_values = {'state': 'tracking', 'c_t': SIM_C_T, 'total_mass': SIM_MASS, 'c_n': 'nan',
                  'input_energy_J': float(script.integral(at, expected_power)[0]),
                  'dissipated_energy_J': float(script.integral(at, expected_power_loss)[0]),
                  'kinetic_energy_integral_Js': float(script.integral(at, expected_kinetic)[0])}
    status = [types['diagnostic_msgs/msg/DiagnosticStatus'](
        level=0, name=name, message='', hardware_id='',
        values=[kv(key=k, value=f'{v:.6g}' if isinstance(v, float) else v)
                for k, v in entries.items()])
        for name, entries in (('snake_gait: gait_node', values), ('snake_sim: sim_node', sim_values))]
    return types['diagnostic_msgs/msg/DiagnosticArray'](header=_header(stamp_ns), status=status)


def expected_power(omega):
    """W, whole-period mean of DAMPING * sum_i dphi_i^2."""
    return DAMPING * N_JOINTS * (2 * ALPHA * omega) ** 2 / 2


def expected_power_loss(omega):
    """W, the fixture sim's friction dissipation."""
    return LOSS_FRACTION * expected_power(omega)


def expected_kinetic(omega):
    """J, the fixture sim's kinetic energy."""
    return KINETIC_PER_OMEGA * omega


@pytest.fixture(scope='module')
def two_gait_bags(tmp_path_factory):
    """omega 3 -> 2.5 rad/s at t = 12.2 s, 25 s, in MCAP (v9) and sqlite3 (v8)."""
    root = tmp_path_factory.mktemp('bags')
    script = GaitScript([(0.0, 3.0), (12.2, 2.5)])
    bags = {}
    for storage, version in (('mcap', 9), ('sqlite3', 8)):
        bags[storage] = root / f'two_gaits_{storage}'
        write_bag(bags[storage], storage, script, 25.0, version=version)
    return bags


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_report_splits_by_gait_status_and_matches_closed_forms(two_gait_bags, storage,
                                                               tmp_path, capsys):
    out = tmp_path / 'report'
    assert report_main([str(two_gait_bags[storage]), '--output', str(out), '--json']) == 0
    data = json.loads(capsys.readouterr().out)
    assert data['storage'] == storage
    assert data['segmentation'] == 'gait_status'
    assert (data['total_mass'], data['c_t']) == (SIM_MASS, SIM_C_T)
    assert data['total_mass_source'] == data['c_t_source'] == 'diagnostics'
    assert set(data['time_bases'].values()) == {'header'}
    first, second = data['segments']
    # The boundary sits at the last status showing the old gait (t = 11.5 s).
    assert first['end_s'] == pytest.approx(11.5, abs=1e-6)
    assert second['start_s'] == pytest.approx(11.5, abs=1e-6)
    assert (first['omega'], second['omega']) == (3.0, 2.5)
    assert first['enabled'] is True and first['alpha'] == ALPHA
    for segment, omega in ((first, 3.0), (second, 2.5)):
        assert segment['period_s'] == pytest.approx(2 * math.pi / omega)
        assert segment['periods_averaged'] >= 3
        assert segment['power_in'] == pytest.approx(expected_power(omega), rel=1e-3)
        assert sum(segment['power_per_joint']) == pytest.approx(segment['power_in'], rel=1e-9)
        assert segment['work_negative'] == pytest.approx(0.0, abs=1e-9)   # tau*dphi >= 0
        assert segment['speed'] == pytest.approx(SPEED, rel=1e-3)
        assert segment['cost_of_transport'] == pytest.approx(
            expected_power(omega) / (SIM_MASS * 9.80665 * SPEED), rel=2e-3)
        assert segment['tow_efficiency'] == pytest.approx(
            SIM_C_T * SIM_MASS * SPEED ** 2 / expected_power(omega), rel=2e-3)
        assert segment['tracking_error_rms'] == pytest.approx(OFFSET, rel=1e-2)
        assert segment['tracking_error_percent'] == pytest.approx(100 * OFFSET / (2 * ALPHA),
                                                                  rel=1e-2)
        # The sim's integrals (6 digits in diagnostics) differenced over the same window:
        # a bug using the segment's ends would take in the omega change at 12.2 s.
        assert segment['power_loss'] == pytest.approx(expected_power_loss(omega), rel=1e-4)
        assert segment['kinetic_energy'] == pytest.approx(expected_kinetic(omega), rel=1e-4)
        assert segment['loss_ratio'] == pytest.approx(
            expected_power_loss(omega) / expected_kinetic(omega), rel=2e-4)
        assert segment['notes'] == []
    assert data['clock_shifts_s'] == dict.fromkeys(data['time_bases'], 0.0)
    assert data['time_bases']['/diagnostics [snake_sim: sim_node]'] == 'header'
    files = data['files']
    assert json.loads(open(files['json']).read()) == data
    rows = list(csv.DictReader(open(files['csv'])))
    assert len(rows) == 2 and 'power_joint_8' in rows[0]
    assert float(rows[1]['loss_ratio']) == second['loss_ratio']
    for key in ('com_path_png', 'joint_angles_png', 'joint_torques_png', 'power_png'):
        assert open(files[key], 'rb').read(8) == b'\x89PNG\r\n\x1a\n'


def test_report_without_gait_status_detects_motion_and_period(tmp_path):
    """No /diagnostics, zero header stamps: receive times, segments from joint motion."""
    bag = tmp_path / 'no_status'
    write_bag(bag, 'mcap', GaitScript([(0.0, 3.0)], moving=(3.0, 13.0)), 16.0,
              stamped=False, with_status=False)
    data = analyse(bag)[0].as_dict()   # the figures only: plotting is tested elsewhere
    assert set(data['time_bases'].values()) == {'receive'}
    description = load_description()
    assert (data['total_mass'], data['c_t']) == (description.total_mass,
                                                 description.surface().c_t)
    assert data['segmentation'] == 'joint_motion'
    assert [s['enabled'] for s in data['segments']] == [False, True, False]
    still, moving, _ = data['segments']
    assert moving['start_s'] == pytest.approx(3.0, abs=0.05)
    assert moving['end_s'] == pytest.approx(13.0, abs=0.05)
    assert moving['period_s'] == pytest.approx(2 * math.pi / 3.0, rel=1e-2)
    assert moving['power_in'] == pytest.approx(expected_power(3.0), rel=1e-2)
    assert moving['tracking_error_rms'] == pytest.approx(OFFSET, rel=2e-2)
    assert still['power_in'] == pytest.approx(0.0, abs=1e-12)
    # No sim diagnostics (as on hardware): no friction figures.
    assert all(s[k] is None for s in data['segments']
               for k in ('power_loss', 'kinetic_energy', 'loss_ratio'))
    assert default_output_dir(bag) == tmp_path / 'no_status_report'


def test_report_aligns_a_robot_clock_that_trails_the_others_when_asked(tmp_path):
    """Joint states stamped 175 ms late: with align_clocks the reference and status move
    onto their clock; without, the offset is measured and warned about, nothing moves."""
    bag = tmp_path / 'lagging'
    write_bag(bag, 'mcap', GaitScript([(0.0, 3.0), (8.2, 2.0)]), 16.0, robot_lag_ns=175_000_000)
    data = analyse(bag, align_clocks=True)[0].as_dict()
    assert data['align_clocks'] is True
    shifts = data['clock_shifts_s']
    assert shifts[interface.TRAJECTORY_TOPIC] == pytest.approx(-0.175, abs=1e-6)
    assert shifts[interface.DIAGNOSTICS_TOPIC] == pytest.approx(-0.175, abs=1e-6)
    assert shifts[interface.ODOM_TOPIC] == shifts[interface.JOINT_STATES_TOPIC] == 0
    assert data['clock_offsets_s'] == shifts | {interface.ODOM_TOPIC: 0.0}
    assert any('shifted onto it' in w for w in data['warnings'])
    assert data['segments'][0]['end_s'] == pytest.approx(7.5, abs=1e-6)  # t0 is on that clock too
    for segment in data['segments']:
        assert segment['tracking_error_rms'] == pytest.approx(OFFSET, rel=1e-2)
        assert segment['power_loss'] is not None   # the sim's integrals moved along

    default = analyse(bag)[0].as_dict()
    assert default['align_clocks'] is False
    assert set(default['clock_shifts_s'].values()) == {0.0}
    assert default['clock_offsets_s'][interface.TRAJECTORY_TOPIC] == pytest.approx(-0.175,
                                                                                   abs=1e-6)
    assert any('not shifted' in w and interface.TRAJECTORY_TOPIC in w
               for w in default['warnings'])


def test_report_keeps_one_header_clock_when_the_sim_sends_late(tmp_path):
    """Header stamps agree; joint states and odom arrive 200 ms later than the rest (a sim
    behind real time under load): by default nothing is shifted and the tracking error
    keeps its true value; shifting by the latencies (align_clocks) would inflate it."""
    bag = tmp_path / 'late_sim'
    write_bag(bag, 'mcap', GaitScript([(0.0, 3.0)]), 12.0, robot_delay_ns=200_000_000)
    data = analyse(bag)[0].as_dict()
    assert set(data['clock_shifts_s'].values()) == {0.0}
    assert data['clock_offsets_s'][interface.TRAJECTORY_TOPIC] == pytest.approx(-0.2, abs=1e-6)
    assert data['clock_offsets_s'][interface.ODOM_TOPIC] == 0.0
    assert any('not shifted' in w for w in data['warnings'])
    (segment,) = data['segments']
    assert segment['tracking_error_rms'] == pytest.approx(OFFSET, rel=1e-2)

    shifted = analyse(bag, align_clocks=True)[0].as_dict()['segments'][0]
    assert shifted['tracking_error_rms'] > 10 * OFFSET


def test_report_cli_prints_one_json_object(two_gait_bags, tmp_path):
    """The installed-style entry (python -m) as the demo runs it: stdout is one JSON object."""
    out = tmp_path / 'cli'
    done = subprocess.run([sys.executable, '-m', 'snake_energy.report', str(two_gait_bags['mcap']),
                           '--output', str(out), '--json'], capture_output=True, text=True,
                          timeout=60)
    assert done.returncode == 0, done.stderr
    data = json.loads(done.stdout)
    assert len(data['segments']) == 2
    assert sorted(p.name for p in out.iterdir()) == sorted(
        ['report.json', 'segments.csv', 'com_path.png', 'joint_angles.png',
         'joint_torques.png', 'power.png'])


def _bag_without_joint_states(path):
    write_bag(path, 'mcap', GaitScript([(0.0, 3.0)]), 2.0, topics=('odom',))
    return path


def _corrupt_bag(path):
    write_bag(path, 'mcap', GaitScript([(0.0, 3.0)]), 2.0)
    (path / f'{path.name}.mcap').write_bytes(b'not an mcap file at all' * 10)
    return path


@pytest.mark.parametrize('make_input, message', [
    (lambda p: p, 'no such file'),
    (lambda p: (p.write_text('hello'), p)[1], 'not a bag'),
    (lambda p: (p.mkdir(), p)[1], 'no metadata.yaml'),
    (_bag_without_joint_states, 'no /joint_states'),
    (_corrupt_bag, 'cannot'),
], ids=['missing', 'plain_file', 'empty_dir', 'no_joint_states', 'corrupt_mcap'])
def test_bad_input_is_one_line_exit_2_nothing_written(tmp_path, capsys, make_input, message):
    bag = make_input(tmp_path / 'input')
    out = tmp_path / 'out'
    assert report_main([str(bag), '--output', str(out)]) == 2
    captured = capsys.readouterr()
    assert captured.out == ''
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('report: error: ') and message in lines[0]
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ['input'] or not bag.exists()


def test_reader_facade_round_trip_and_errors(tmp_path):
    bag_path = tmp_path / 'rt'
    msg = types['std_msgs/msg/Float64'](data=1.5)
    with BagWriter(bag_path, 'sqlite3') as bag:
        bag.add_topic('/x', 'std_msgs/msg/Float64')
        for k in range(3):
            bag.write('/x', T0_NS + k, TYPESTORE.serialize_cdr(msg, 'std_msgs/msg/Float64'))
        with pytest.raises(BagError, match='no definition'):
            bag.add_topic('/y', 'nope_msgs/msg/Nothing')
    with BagReader(bag_path) as bag:
        assert bag.storage == 'sqlite3'
        assert bag.topics['/x'].message_count == 3
        raws = list(bag.raw_messages(['/x']))
        assert [r.log_time_ns for r in raws] == [T0_NS, T0_NS + 1, T0_NS + 2]
        assert bag.decode(raws[0]).data == 1.5
        broken = raws[0].__class__('/x', 'std_msgs/msg/Float64', 0, b'\x00\x01')
        with pytest.raises(BagError, match='cannot decode'):
            bag.decode(broken)
    with pytest.raises(BagError, match='cannot create bag'):
        BagWriter(bag_path, 'mcap')
    # A complete storage file opens on its own, without metadata.yaml.
    mcap_path = tmp_path / 'lone'
    with BagWriter(mcap_path, 'mcap') as bag:
        bag.add_topic('/x', 'std_msgs/msg/Float64')
        bag.write('/x', T0_NS, TYPESTORE.serialize_cdr(msg, 'std_msgs/msg/Float64'))
    (mcap_path / 'metadata.yaml').unlink()
    with BagReader(mcap_path / 'lone.mcap') as bag:
        assert bag.storage == 'mcap'
        assert [bag.decode(r).data for r in bag.raw_messages()] == [1.5]


def _status_at(t_s, omega, enabled=True):
    return GaitStatus(int(t_s * 1e9), SerpenoidParams(ALPHA, BETA, 0.0, omega), enabled)


def test_slewing_statuses_join_the_gait_they_settle_on():
    statuses = [_status_at(t, w) for t, w in
                ((1, 3.0), (2, 3.0), (3, 2.8), (4, 2.5), (5, 2.2), (6, 2.0), (7, 2.0),
                 (8, 2.0))] + [_status_at(9, 2.0, False), _status_at(10, 2.0, False)]
    segments = segments_from_gait_status(statuses, 0, int(11e9))
    assert [(s.start_ns / 1e9, s.end_ns / 1e9, s.params.omega, s.enabled) for s in segments] == [
        (0, 2, 3.0, True), (2, 8, 2.0, True), (8, 11, 2.0, False)]
    assert segments[2].period_s is None and segments[1].period_s == pytest.approx(math.pi)


def test_motion_segments_fold_short_blips():
    t = np.arange(0, 10, 0.01)
    velocity = np.zeros((len(t), 2))
    velocity[(t > 2) & (t < 8)] = 1.0
    velocity[(t > 4) & (t < 4.3)] = 0.0     # a 0.3 s pause is not a segment
    segments = segments_from_motion((t * 1e9).astype(np.int64), velocity)
    assert [s.enabled for s in segments] == [False, True, False]
    assert segments[1].start_ns / 1e9 == pytest.approx(2.0, abs=0.6)
    assert segments_from_motion((t * 1e9).astype(np.int64), np.zeros((len(t), 2)))[0].source \
        == 'whole_bag'


def test_sim_ledger_window_means_stay_within_one_sim_run():
    """The sim restarts at t = 10 s (integrals from 0 again): P_L 1 W before, 2 W after."""
    t = np.arange(0.0, 20.0, 0.5)
    since = np.where(t < 10.0, t, t - 10.0)
    rate = np.where(t < 10.0, 1.0, 2.0)
    ledger = SimEnergyLedger('/diagnostics [sim]', (t * 1e9).astype(np.int64), 3 * rate * since,
                             rate * since, 0.5 * rate * since)

    def means(start_s, end_s):
        return ledger.window_means(int(start_s * 1e9), int(end_s * 1e9))

    assert means(2.2, 8.1) == pytest.approx((3.0, 1.0, 0.5, 5.9))
    assert means(12.3, 18.7) == pytest.approx((6.0, 2.0, 1.0, 6.4))
    assert means(17.0, 30.0) == pytest.approx((6.0, 2.0, 1.0, 2.5))   # cut to the samples
    assert means(7.0, 12.0)[1] == pytest.approx(1.0)   # the run it overlaps most
    assert means(25.0, 30.0) is None
