"""sim_node benchmark: how much faster than real time the sim node's own work runs.

Runs ``SimNode``'s physics batches in this process flat out (no pacing, no
other processes), with a gait trajectory in the buffer, and measures, in one
run:

1. the cost of one physics step inside the node (trajectory sampling plus
   ``SnakeStepper.step``) against ``SnakeStepper.step`` alone;
2. the cost of one publication (state snapshot, energy ledger, JointState and
   Odometry messages);
3. the headroom: simulated seconds per CPU second for the node's whole tick
   (1 kHz physics, 100 Hz publishing). At real time the node needs
   1/headroom of a core; the rest is the margin ``physics_load`` reports;
4. the bare servo step now against the one before the second-order integrator
   (``bench_dynamics.BEFORE_COMMIT``, loaded from git), alternating, same run.

Usage: ``python benchmarks/bench_sim_node.py [--seconds S] [--json]``.
"""
from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from snake_gait.core import PAPER_EFFICIENT_GAIT, serpenoid


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--seconds', type=float, default=5.0, help='simulated seconds per part')
    parser.add_argument('--json', action='store_true')
    options = parser.parse_args()
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    import rclpy
    rclpy.init()
    from snake_sim.sim_node import SimNode
    node = SimNode()
    try:
        results = measure(node, options.seconds)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    if options.json:
        print(json.dumps(results))
        return
    print(f'SnakeStepper.step alone        {results["step_us"]:8.1f} us')
    print(f'node physics step (sample+step) {results["node_step_us"]:7.1f} us '
          f'({results["node_step_us"] / results["step_us"]:.2f}x the bare step)')
    print(f'publication (snapshot + 2 msgs) {results["publish_us"]:7.1f} us')
    print(f'headroom: {results["headroom"]:.2f}x real time flat out -> '
          f'{100 / results["headroom"]:.0f} % of a core at real time')
    if 'step_before_us' in results:
        print(f'servo step, workspace: before {results["step_before_us"]:.1f} us, now '
              f'{results["step_now_us"]:.1f} us (now / before = '
              f'{results["step_now_us"] / results["step_before_us"]:.2f})')
    print(f'(load average {results["load_average"]:.2f} on {os.cpu_count()} cores)')


def measure(node, seconds: float) -> dict:
    robot, dt = node.robot, node.settings.dt
    per_publish = node.settings.steps_per_publish
    # One long trajectory of the efficient gait, as if received now: as many points as the
    # buffer takes (100), with velocities (cubic Hermite in between).
    times = np.linspace(0.0, 4 * seconds + 1.0, 100)
    q, dq, _ = serpenoid(times, PAPER_EFFICIENT_GAIT, robot.n_joints)
    node.buffer.accept(0.0, robot.joint_names, times, q, dq, start_s=0.0)

    steps = int(seconds / dt)
    zeros = np.zeros(robot.n_joints)
    started = time.process_time()
    for _ in range(steps):
        node.stepper.step(zeros, zeros)
    step_s = (time.process_time() - started) / steps

    started = time.process_time()
    for _ in range(steps // per_publish):
        node._advance(per_publish)
    node_step_s = (time.process_time() - started) / steps

    started = time.process_time()
    for _ in range(steps // per_publish):
        node._publish_state()
    publish_s = (time.process_time() - started) / (steps // per_publish)

    started = time.process_time()
    for _ in range(steps // per_publish):
        node._advance(per_publish)
        node._publish_state()
    tick_s = time.process_time() - started
    results = {'step_us': 1e6 * step_s, 'node_step_us': 1e6 * node_step_s,
               'publish_us': 1e6 * publish_s, 'headroom': seconds / tick_s}
    results.update(before_after(node.stepper, steps))
    results['load_average'] = os.getloadavg()[0]
    return results


def before_after(stepper, steps: int) -> dict:
    """The stepper's workspace step now and before the second-order integrator, on the paper gait."""
    import bench_dynamics
    before = bench_dynamics.committed_integrators()
    if before is None:
        return {}
    q, dq, _ = serpenoid(stepper.dt * np.arange(1, steps + 1), PAPER_EFFICIENT_GAIT, stepper.n_joints)
    old, now = bench_dynamics.before_after_loops(before, stepper.model, stepper.friction, q, dq)
    return {'step_before_us': old, 'step_now_us': now}


if __name__ == '__main__':
    main()
