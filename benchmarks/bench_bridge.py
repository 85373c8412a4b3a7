"""Bridge benchmark: trajectory-to-bus latency, CPU per control cycle, highest rate.

Runs on python-can's virtual bus in this process (no wire time: the bus itself
is budgeted in docs/hardware_bridge.md), with the module emulator answering.

1. Latency from publishing a ``JointTrajectory`` to the first SETPOINT frame on
   the bus that carries it (through DDS, bridge_node's subscription, the core,
   its next control cycle and python-can), p50/p99; it includes the wait for the
   next cycle, up to one control period.
2. CPU time of one ``BridgeCore.step`` (the node's control timer) following a
   gait, and the whole process's CPU per cycle (bridge, emulator, bus threads).
3. The highest closed-loop rate: each cycle waits until all servo modules have
   answered its SYNC before the next one starts.

Usage: ``python benchmarks/bench_bridge.py [--seconds S] [--json]``.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import threading
import time

import numpy as np

from snake_description.description import load_description
from snake_gait.core import PAPER_EFFICIENT_GAIT, GaitGenerator
from snake_hw_bridge.core import bus_load
from snake_hw_bridge.core import protocol as proto
from snake_hw_bridge.core.bridge import BridgeSettings
from snake_hw_bridge.core.loopback import LoopbackRig, virtual_config

# Watchdogs wide open: the benchmark measures speed, and a loaded machine must not fault it.
BENCH_SETTINGS = BridgeSettings(command_timeout_s=60.0, disable_timeout_s=120.0,
                                feedback_timeout_cycles=10_000, status_timeout_s=60.0)


def percentile(values, q: float) -> float:
    return float(np.percentile(np.asarray(values), q))


def gait_trajectory(description, horizon_s: float):
    gait = GaitGenerator(description.n_joints, PAPER_EFFICIENT_GAIT,
                         position_limit=description.limits.position, amplitude_rate=1.0,
                         omega_rate=1.0, ramp_time=0.5)
    gait.enable(True)
    gait.step(1.0)
    times = np.linspace(0.0, horizon_s, int(horizon_s * 50) + 1)
    sample = gait.sample(times)
    return times, sample.q, sample.dq


def cpu_per_cycle(description, cycles: int) -> dict:
    """Thread CPU of BridgeCore.step and process CPU per cycle, following a gait."""
    with LoopbackRig(virtual_config(), description, BENCH_SETTINGS) as rig:
        rig.run_until(lambda: not any(m.stale for m in rig.bridge.modules), 2.0)
        times, q, dq = gait_trajectory(description, horizon_s=cycles * rig.period_s + 1.0)
        now = time.monotonic()
        rig.bridge.set_trajectory(description.joint_names, times, q, dq, now, now)
        step_cpu = []
        process_start, wall_start = time.process_time(), time.monotonic()
        next_cycle = time.monotonic()
        for _ in range(cycles):
            delay = next_cycle - time.monotonic()
            if delay > 0:
                time.sleep(delay)      # pace at the control rate, as the node's timer does
            next_cycle += rig.period_s
            now = time.monotonic()
            start = time.thread_time()
            rig.bridge.step(now)
            step_cpu.append(time.thread_time() - start)
            rig.emulator.tick(now)
        process_cpu = time.process_time() - process_start
        wall = time.monotonic() - wall_start
        late = sum(m.late_replies for m in rig.bridge.modules)
    return {'step_cpu_mean_us': 1e6 * statistics.fmean(step_cpu),
            'step_cpu_p99_us': 1e6 * percentile(step_cpu, 99),
            'process_cpu_per_cycle_us': 1e6 * process_cpu / cycles,
            'paced_rate_hz': cycles / wall, 'late_replies': late}


def closed_loop_rate(description, seconds: float) -> dict:
    """Cycles per second when every cycle waits for all FEEDBACK answering its SYNC."""
    with LoopbackRig(virtual_config(), description, BENCH_SETTINGS) as rig:
        rig.run_until(lambda: not any(m.stale for m in rig.bridge.modules), 2.0)
        bridge = rig.bridge
        servo_ids = {proto.feedback_id(n) for n in bridge.protocol.servo_node_ids}
        answered = threading.Event()
        replies = {'sync': -1, 'count': 0}

        def on_frame(msg):      # on the bridge's Notifier thread
            if msg.arbitration_id in servo_ids and len(msg.data) == 8:
                echo = bridge.protocol.decode(msg).sync_echo
                if echo == replies['sync']:
                    replies['count'] += 1
                    if replies['count'] == len(servo_ids):
                        answered.set()
        bridge.notifier.add_listener(on_frame)
        times, q, dq = gait_trajectory(description, horizon_s=seconds + 2.0)
        now = time.monotonic()
        bridge.set_trajectory(description.joint_names, times, q, dq, now, now)
        cycles, timeouts = 0, 0
        start = time.monotonic()
        end = start + seconds
        while time.monotonic() < end:
            answered.clear()
            replies['sync'], replies['count'] = (bridge.last_sync + 1) % 256, 0
            now = time.monotonic()
            bridge.step(now)
            rig.emulator.tick(now)
            if not answered.wait(0.1):
                timeouts += 1
            cycles += 1
        rate = cycles / (time.monotonic() - start)
    return {'closed_loop_rate_hz': rate, 'closed_loop_timeouts': timeouts}


def ros_latency(description, messages: int) -> dict:
    """Publish -> first SETPOINT frame carrying the message, through bridge_node."""
    import can
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    from snake_description import interface
    from snake_hw_bridge.bridge_node import BridgeNode
    from snake_hw_bridge.emulator_node import EmulatorNode

    config = virtual_config()
    for name in ('bridge_node', 'module_emulator'):
        rclpy.logging.set_logger_level(name, rclpy.logging.LoggingSeverity.WARN)
    forced = [Parameter('interface', value='virtual'), Parameter('channel', value=config.channel)]
    context = rclpy.Context()
    rclpy.init(context=context)
    emulator = EmulatorNode(context=context, parameter_overrides=forced)
    bridge = BridgeNode(context=context, parameter_overrides=forced)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(emulator)
    executor.add_node(bridge)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    monitor = can.Bus(interface='virtual', channel=config.channel)
    sent_at: dict[int, float] = {}
    latencies: list[float] = []
    setpoint_id = proto.SETPOINT_IDS[0]
    protocol = bridge.core.protocol

    def on_frame(msg):
        if msg.arbitration_id == setpoint_id:
            position = protocol.decode(msg).joints[1][0]
            key = int(round(position / 5e-4))
            if key in sent_at:
                latencies.append(msg.timestamp - sent_at.pop(key))
    notifier = can.Notifier(monitor, [on_frame], timeout=0.05)
    publisher_node = rclpy.create_node('bench_publisher', context=context)
    publisher = publisher_node.create_publisher(JointTrajectory, interface.TRAJECTORY_TOPIC, 1)
    try:
        deadline = time.monotonic() + 10.0
        while publisher.get_subscription_count() == 0 and time.monotonic() < deadline:
            time.sleep(0.01)
        for k in range(1, messages + 1):
            position = 5e-4 * k         # small steps: the velocity limit never delays one
            msg = JointTrajectory()
            msg.joint_names = list(description.joint_names)
            msg.points = [JointTrajectoryPoint(positions=[position] * description.n_joints)]
            sent_at[k] = time.time()    # virtual-bus frame timestamps are time.time()
            publisher.publish(msg)
            time.sleep(0.02)            # 50 Hz, the gait node's rate
        time.sleep(0.1)
    finally:
        notifier.stop()
        monitor.shutdown()
        executor.shutdown()
        bridge.destroy_node()
        emulator.destroy_node()
        publisher_node.destroy_node()
        context.try_shutdown()
    return {'latency_p50_ms': 1e3 * percentile(latencies, 50),
            'latency_p99_ms': 1e3 * percentile(latencies, 99),
            'latency_samples': len(latencies), 'messages': messages}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seconds', type=float, default=3.0, help='length of each part, s')
    parser.add_argument('--json', action='store_true', help='print one JSON object only')
    args = parser.parse_args(argv)
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    description = load_description()
    rate = proto.DEFAULT_CONTROL_RATE_HZ
    budget = bus_load.budget(proto.Protocol.for_description(description), rate,
                             description.can.bitrate)
    results = {'control_rate_hz': rate, 'n_modules': len(description.can.node_ids)}
    results.update(cpu_per_cycle(description, int(args.seconds * rate)))
    results.update(closed_loop_rate(description, args.seconds))
    results.update(ros_latency(description, int(args.seconds * 50)))
    results['bus_limited_rate_hz'] = budget.max_rate_hz
    results['sustainable_rate_hz'] = min(results['closed_loop_rate_hz'], budget.max_rate_hz)
    period_us = 1e6 / rate
    results['cpu_duty_at_200hz'] = results['process_cpu_per_cycle_us'] / period_us
    results['closed_loop_over_target'] = results['closed_loop_rate_hz'] / bus_load.TARGET_RATE_HZ
    if args.json:
        print(json.dumps(results))
        return 0
    print(f'bridge benchmark, {results["n_modules"]} modules, virtual bus, '
          f'{os.cpu_count()} CPUs')
    print(f'  trajectory -> SETPOINT frame   p50 {results["latency_p50_ms"]:.2f} ms   '
          f'p99 {results["latency_p99_ms"]:.2f} ms   ({results["latency_samples"]} of '
          f'{results["messages"]} messages; includes up to one {1e3 / rate:.0f} ms cycle wait)')
    print(f'  BridgeCore.step CPU            mean {results["step_cpu_mean_us"]:.0f} us   '
          f'p99 {results["step_cpu_p99_us"]:.0f} us')
    print(f'  process CPU per cycle          {results["process_cpu_per_cycle_us"]:.0f} us '
          f'(bridge + emulator + bus threads) = {100 * results["cpu_duty_at_200hz"]:.1f} % of '
          f'one core at {rate:g} Hz')
    print(f'  closed-loop rate (9 modules)   {results["closed_loop_rate_hz"]:.0f} Hz '
          f'({results["closed_loop_over_target"]:.2f}x the 250 Hz target; '
          f'{results["closed_loop_timeouts"]} cycles without all replies)')
    print(f'  bus-limited rate (<= 60 % of {description.can.bitrate / 1e6:g} Mbit/s) '
          f'{results["bus_limited_rate_hz"]} Hz  ->  sustainable '
          f'{results["sustainable_rate_hz"]:.0f} Hz')
    print(json.dumps(results))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
