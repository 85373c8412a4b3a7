"""gait_node's published derivatives, checked on the topic across consecutive messages.

The installed gait_node runs as a separate process; the test starts it (start
ramp), changes beta 0.8 -> 1.3, omega 3 -> 2 rad/s and gamma through the
parameter service, then stops the gait (stop ramp), and collects every
message at 50 Hz. Checked, from the messages alone:

- the first points' velocities against the three-point central difference of
  consecutive messages' first-point positions, and the accelerations against
  that of the velocities;
- every message's horizon against the next message's first point (the points
  a message carries are the generator's future, slews and ramps included),
  except across the two commands, which change that future.

Tolerances come from the step: the non-uniform three-point derivative C of f
at t_k, gaps h1, h2 (~20 ms) to the neighbours, has |C(f) - f'| <=
h1*h2/6 * |f'''|, O(h^2). For the accelerations f''' is q'''', and q''' jumps
where a slew's raw reference turns (ddq stays continuous; see
snake_gait.core.ramps), adding (h1+h2)/8 * the jump. Both are bounded from the
positions alone, by their divided differences around t_k, times 2 for the
variation inside a window (:func:`tolerances`). The floors cover the stamps:
the node reads its clock as float seconds since the epoch, ~0.24 us
resolution, ~1e-6 rad of position at these speeds.
"""
import numpy as np
import pytest
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter
from std_srvs.srv import SetBool
from trajectory_msgs.msg import JointTrajectory

from snake_description import interface

pytestmark = pytest.mark.slow

RATE_HZ = 50.0
VELOCITY_FLOOR = 2e-3      # rad/s: ~1e-6 rad of stamp rounding / 20 ms, with margin
ACCELERATION_FLOOR = 2e-1  # rad/s^2: the same, divided once more
HORIZON_TOLERANCE = 1e-5   # rad: stamp rounding plus the quintic interpolation


def set_parameters(ros_node, **values):
    request = SetParameters.Request(
        parameters=[Parameter(k, value=v).to_parameter_msg() for k, v in values.items()])
    return ros_node.call(SetParameters, '/gait_node/set_parameters', request).results


def stamp_s(msg) -> float:
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


def point_arrays(msg):
    """(times s from the stamp (P,), q, dq, ddq (P, n)) of one message."""
    times = np.array([p.time_from_start.sec + p.time_from_start.nanosec * 1e-9
                      for p in msg.points])
    q, dq, ddq = (np.array([list(getattr(p, f)) for p in msg.points])
                  for f in ('positions', 'velocities', 'accelerations'))
    return times, q, dq, ddq


def first_points(messages):
    """(t s, q rad, dq rad/s, ddq rad/s^2) of each message's first point, (K,), (K, n)."""
    t = np.array([stamp_s(m) for m in messages])
    q, dq, ddq = (np.array([list(getattr(m.points[0], f)) for m in messages])
                  for f in ('positions', 'velocities', 'accelerations'))
    return t - t[0], q, dq, ddq


def central_difference(t, f):
    """Non-uniform three-point derivative of f (K, n) at t[1:-1]."""
    h1, h2 = (np.diff(t)[:-1])[:, None], (np.diff(t)[1:])[:, None]
    return (h1 ** 2 * f[2:] - h2 ** 2 * f[:-2] + (h2 ** 2 - h1 ** 2) * f[1:-1]) / (
        h1 * h2 * (h1 + h2))


def divided_difference(t, f, order):
    """order! * f[t_j, ..., t_j+order]: the order-th derivative somewhere in the window."""
    d = f
    for level in range(1, order + 1):
        d = (d[1:] - d[:-1]) / (t[level:] - t[:-level])[:, None]
    return d * float(np.prod(range(1, order + 1)))


def windows_around(count, size, order, reach):
    """Rows of the order-th divided differences within samples k-reach .. k+reach."""
    k = np.arange(1, count - 1)
    return [np.clip(k - shift, 0, size - 1) for shift in range(reach, order - reach - 1, -1)]


def tolerances(t, q):
    """Velocity and acceleration tolerances (K-2, n) at t[1:-1], from the positions alone."""
    d3, d4 = divided_difference(t, q, 3), divided_difference(t, q, 4)
    near3 = np.array([d3[w] for w in windows_around(len(t), len(d3), 3, 2)])
    wide3 = np.array([d3[w] for w in windows_around(len(t), len(d3), 3, 3)])
    near4 = np.array([d4[w] for w in windows_around(len(t), len(d4), 4, 3)])
    h1, h2 = (np.diff(t)[:-1])[:, None], (np.diff(t)[1:])[:, None]
    velocity = h1 * h2 / 6.0 * 2.0 * np.abs(near3).max(axis=0)
    acceleration = ((h1 + h2) / 8.0 * 2.0 * (wide3.max(axis=0) - wide3.min(axis=0))
                    + h1 * h2 / 6.0 * 2.0 * np.abs(near4).max(axis=0))
    return velocity + VELOCITY_FLOOR, acceleration + ACCELERATION_FLOOR


def quintic_hermite(t0, t1, start, end, t):
    """The quintic through (q, dq, ddq) = start at t0 and end at t1, at t."""
    h, x = t1 - t0, (t - t0) / (t1 - t0)
    (q0, v0, a0), (q1, v1, a1) = start, end
    basis = [1 - 10 * x**3 + 15 * x**4 - 6 * x**5, x - 6 * x**3 + 8 * x**4 - 3 * x**5,
             0.5 * (x**2 - 3 * x**3 + 3 * x**4 - x**5), 10 * x**3 - 15 * x**4 + 6 * x**5,
             -4 * x**3 + 7 * x**4 - 3 * x**5, 0.5 * (x**3 - 2 * x**4 + x**5)]
    return (basis[0] * q0 + basis[1] * h * v0 + basis[2] * h * h * a0
            + basis[3] * q1 + basis[4] * h * v1 + basis[5] * h * h * a1)


def horizon_errors(messages):
    """max |next first point - this message's horizon at the next stamp| (rad), per pair."""
    errors = []
    for msg, nxt in zip(messages[:-1], messages[1:]):
        offset = stamp_s(nxt) - stamp_s(msg)
        times, q, dq, ddq = point_arrays(msg)
        j = int(np.clip(np.searchsorted(times, offset) - 1, 0, len(times) - 2))
        predicted = quintic_hermite(times[j], times[j + 1], (q[j], dq[j], ddq[j]),
                                    (q[j + 1], dq[j + 1], ddq[j + 1]), offset)
        errors.append(np.abs(predicted - np.array(nxt.points[0].positions)).max())
    return np.array(errors)


def summary(name, error, tolerance):
    return (f'{name}: max {error.max():.3g}, p99 {np.percentile(error, 99):.3g}, '
            f'worst error/tolerance {(error / tolerance).max():.3g}')


def test_published_derivatives_are_exact_across_slews_and_ramps(launch_node, ros_node):
    process = launch_node('snake_gait', 'gait_node', params=dict(
        alpha=0.6, beta=0.8, gamma=0.05, omega=3.0, ramp_time_s=1.0, rate_hz=RATE_HZ))
    received = ros_node.collect(JointTrajectory, interface.TRAJECTORY_TOPIC, qos=100)
    assert ros_node.spin_until(lambda: len(received) >= 60, timeout=20.0), process.output()
    commands = []                   # (first, last) message pairs a command may fall in
    before = len(received)
    results = set_parameters(ros_node, beta=1.3, omega=2.0, gamma=-0.05)
    assert all(r.successful for r in results), [r.reason for r in results]
    commands.append((before - 1, len(received)))
    # Slews: beta 0.5 rad at amplitude_rate 0.5 rad/s is 1 s, plus the smoothing.
    assert ros_node.spin_until(lambda: len(received) >= before + 100, timeout=15.0)
    before = len(received)
    response = ros_node.call(SetBool, '/gait_node/enable', SetBool.Request(data=False))
    assert response.success
    commands.append((before - 1, len(received)))
    assert ros_node.spin_until(lambda: len(received) >= before + 70, timeout=15.0)

    t, q, dq, ddq = first_points(received)
    # In order; a late timer only widens a gap (the node steps by its clock).
    assert np.all(np.diff(t) > 0)
    assert np.abs(dq).max() > 1.0 and np.abs(ddq).max() > 1.0      # the gait did move

    v_tol, a_tol = tolerances(t, q)
    v_error = np.abs(dq[1:-1] - central_difference(t, q))
    a_error = np.abs(ddq[1:-1] - central_difference(t, dq))
    horizon = horizon_errors(received)
    unchanged = np.ones(len(horizon), dtype=bool)
    for first, last in commands:
        unchanged[max(first, 0):last + 1] = False
    report = '\n'.join([
        summary('velocity vs D(position), rad/s', v_error, v_tol),
        summary('acceleration vs D(velocity), rad/s^2', a_error, a_tol),
        f'horizon vs next first point, rad: max {horizon[unchanged].max():.3g}, '
        f'p99 {np.percentile(horizon[unchanged], 99):.3g} '
        f'(across the commands: max {horizon[~unchanged].max():.3g})',
        f'tolerances: velocity <= {v_tol.max():.3g} rad/s, acceleration <= {a_tol.max():.3g} '
        f'rad/s^2, {len(received)} messages'])
    print(report)
    assert np.all(v_error <= v_tol), report
    assert np.all(a_error <= a_tol), report
    assert horizon[unchanged].max() <= HORIZON_TOLERANCE, report
