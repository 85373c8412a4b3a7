"""HIL power probe: the body's mean power against the mean over the bridge's FEEDBACK samples.

The hardware-in-the-loop body (snake_sim's dynamics plug-in, paper_efficient, 1 kHz
physics) behind the module emulator, the bridge core in front of it, on python-can's
virtual bus in this process, fed the paper's efficient shape at omega 1.856 rad/s
(0.05 m/s on the simulator). Prints the mean of sum(tau*dq) over the last
``--periods`` whole gait periods at every physics step (what the body takes) and over the joint
states the bridge reports once per loop (what the energy monitor averages on the
robot), and their ratio. The README's known limit on power through the bridge quotes
its runs.

Usage: ``python benchmarks/probe_hil_power.py [--seconds S] [--periods N]``.
"""
from __future__ import annotations

import argparse
import dataclasses
import importlib.util
import time
from pathlib import Path

import numpy as np

from snake_gait.core import PAPER_EFFICIENT_GAIT, GaitGenerator, stream_first_points
from snake_sim.emulator_body import dynamics_body

SUITE_PATH = Path(__file__).resolve().parents[1] / 'snake_hw_bridge' / 'test' / \
    'test_bridge_back2back.py'
OMEGA = 1.856       # rad/s, the paper's shape at 0.05 m/s on paper_efficient


def _suite():
    # The back-to-back suite's rig helpers live in a test directory, not a package.
    spec = importlib.util.spec_from_file_location('back2back_suite', SUITE_PATH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--seconds', type=float, default=25.0, help='s of gait run')
    parser.add_argument('--periods', type=int, default=3, help='whole periods averaged at the end')
    args = parser.parse_args()
    window_s = args.periods * 2.0 * np.pi / OMEGA
    suite = _suite()
    body = dynamics_body(suite.DESCRIPTION, surface='paper_efficient', physics_rate_hz=1000.0)
    step_power = []
    step = body.stepper.step

    def step_and_record(q, dq):
        step(q, dq)
        state = body.stepper.state
        step_power.append(float(np.dot(state.joint_efforts, state.joint_velocities)))
    body.stepper.step = step_and_record
    settings = dataclasses.replace(suite.STREAMING, command_timeout_s=60.0,
                                   disable_timeout_s=120.0, feedback_timeout_cycles=200)
    with suite.ScaledRig(suite.virtual_config(), suite.DESCRIPTION, settings, None,
                         watchdog_timeout_s=2.0, body=body) as rig:
        suite.reporting(rig)
        gait = GaitGenerator(suite.N_JOINTS, dataclasses.replace(PAPER_EFFICIENT_GAIT,
                                                                 omega=OMEGA),
                             position_limit=suite.DESCRIPTION.limits.position,
                             amplitude_rate=1.0, omega_rate=1.0, ramp_time=0.5)
        gait.enable(True)
        times, q, dq = stream_first_points(gait, args.seconds + 5.0, 100)
        start = time.monotonic()
        rig.bridge.set_trajectory(suite.NAMES, times, q, dq, start, start)
        sampled = []      # (s, W) of the bridge's joint state, once per loop

        def sample() -> bool:
            state = rig.bridge.joint_state()
            now = time.monotonic() - start
            sampled.append((now, float(np.dot(state.efforts, state.velocities))))
            return now > args.seconds
        rig.run_until(sample, args.seconds + 15.0)
    body_mean = float(np.mean(step_power[-int(round(window_s * 1000.0)):]))   # 1 kHz steps
    reported = [p for t, p in sampled if t > sampled[-1][0] - window_s]
    feedback_mean = float(np.mean(reported))
    print(f'last {args.periods} periods ({window_s:.2f} s): body {body_mean:.4f} W at every physics step; '
          f'bridge joint states {feedback_mean:.4f} W ({len(reported)} samples); '
          f'ratio {feedback_mean / body_mean:.3f}')


if __name__ == '__main__':
    main()
