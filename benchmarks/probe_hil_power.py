"""HIL power probe: the body's own input work against what the joint states give.

The hardware-in-the-loop body (snake_sim's dynamics plug-in, paper_efficient, 1 kHz
physics) behind the module emulator, the bridge core in front of it, on python-can's
virtual bus in this process, fed the paper's efficient shape at omega 1.856 rad/s
(0.05 m/s on the simulator). Over the last ``--periods`` whole gait periods it prints
the body's mean power (its work at every physics step over its time) and, from the
bridge's joint states (one per SYNC, ``BridgeCore.joint_states_since``), the energy
figures' rule (mean torque times displacement per interval,
``snake_energy.core.figures.interval_work``) and the plain mean of tau*dq over the
samples, with their ratios to the body. ``--load N`` runs N busy processes beside it
(a loaded robot computer: late SYNCs, loops catching up). The README's section on
power through the bridge quotes its runs. It prints how much physics the body
stepped in the run's wall time (the two agree when the emulator's clock never goes
back). ``--estimate`` also fits the ground to the last 8 s of those joint states
(``snake_sim.core.terrain.estimate_viscous_friction``, as terrain_estimator does: the
terrain chain through the CAN bridge) and prints C_T, C_N and R^2 against
paper_efficient's 1, 10 1/s; how far the stamps' intervals and those of
``terrain.sample_instants`` are from the intervals the means cover (the instants the
emulator sampled its body at, read off ``EmulatorCore._on_sync``); the fit on those
instants (what stamps at the SYNC's send would give); and the fit without what issue
13's live chain added (the stamps for instants, gaps at 1.5x, sample by sample,
unweighted, unresolved stretches kept). Measured on the 2-core machine, three runs, two
with ``--load 1``: stamps 0.27-3.78 ms RMS off, sample_instants 10-34 us; C_T
0.991-1.004, C_N 9.35-10.08, R^2 0.996-1.000; without: C_T 0.001-0.98, C_N 0.96-10.1,
R^2 -17.8-0.92; the body 25.012-25.026 s of physics in 25.010-25.013 s; work rule
1.000 idle, 1.010-1.019 loaded.

Usage: ``python benchmarks/probe_hil_power.py [--seconds S] [--periods N] [--load N]
[--estimate]``.
"""
from __future__ import annotations

import argparse
import dataclasses
import importlib.util
import multiprocessing
import time
from pathlib import Path

import numpy as np

from snake_energy.core.figures import interval_work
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


def _busy(seconds: float) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        pass


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--seconds', type=float, default=25.0, help='s of gait run')
    parser.add_argument('--periods', type=int, default=3, help='whole periods averaged at the end')
    parser.add_argument('--load', type=int, default=0, help='busy processes beside the rig')
    parser.add_argument('--estimate', action='store_true',
                        help='fit the ground to the last 8 s of joint states')
    args = parser.parse_args()
    window_s = args.periods * 2.0 * np.pi / OMEGA
    suite = _suite()
    body = dynamics_body(suite.DESCRIPTION, surface='paper_efficient', physics_rate_hz=1000.0)
    settings = dataclasses.replace(suite.STREAMING, command_timeout_s=60.0,
                                   disable_timeout_s=120.0, feedback_timeout_cycles=200)
    hogs = [multiprocessing.Process(target=_busy, args=(args.seconds + 20.0,), daemon=True)
            for _ in range(args.load)]
    for hog in hogs:
        hog.start()
    with suite.ScaledRig(suite.virtual_config(), suite.DESCRIPTION, settings, None,
                         watchdog_timeout_s=2.0, body=body) as rig:
        suite.reporting(rig)
        gait = GaitGenerator(suite.N_JOINTS, dataclasses.replace(PAPER_EFFICIENT_GAIT,
                                                                 omega=OMEGA),
                             position_limit=suite.DESCRIPTION.limits.position,
                             amplitude_rate=1.0, omega_rate=1.0, ramp_time=0.5)
        gait.enable(True)
        instants = _record_sample_instants(rig.emulator)
        stepped = (body.steps, time.monotonic())
        times, q, dq = stream_first_points(gait, args.seconds + 5.0, 100)
        start = time.monotonic()
        rig.bridge.set_trajectory(suite.NAMES, times, q, dq, start, start)
        states = []          # the bridge's joint states, one per SYNC answered
        body_work = []       # (s, J, s): monotonic time, the body's work and time

        def sample() -> bool:
            since = states[-1].stamp_s if states else -np.inf
            states.extend(rig.bridge.joint_states_since(since))
            now = time.monotonic()
            body_work.append((now, body.interval_means.work_j, body.interval_means.time_s))
            return now - start > args.seconds
        rig.run_until(sample, args.seconds + 15.0)
        stepped = ((body.steps - stepped[0]) * body.dt, time.monotonic() - stepped[1])
    for hog in hogs:
        hog.terminate()
    t = np.array([s.stamp_s for s in states])
    kept = t > t[-1] - window_s
    t, positions = t[kept], np.array([s.positions for s in states])[kept]
    velocities = np.array([s.velocities for s in states])[kept]
    efforts = np.array([s.efforts for s in states])[kept]
    work, _ = interval_work(t, positions, efforts, t[0], t[-1])
    rule = float(work.sum()) / (t[-1] - t[0])
    plain = float(np.mean(np.sum(velocities * efforts, axis=1)))
    marks = np.array(body_work)
    first = int(np.searchsorted(marks[:, 0], marks[-1, 0] - window_s))
    truth = (marks[-1, 1] - marks[first, 1]) / (marks[-1, 2] - marks[first, 2])
    print(f'last {args.periods} periods ({window_s:.2f} s), {args.load} busy processes: '
          f'body {truth:.4f} W; joint states ({len(t)}, one per SYNC): work rule {rule:.4f} W '
          f'(ratio {rule / truth:.3f}), plain mean of tau*dq {plain:.4f} W '
          f'(ratio {plain / truth:.3f})')
    print(f'the body stepped {stepped[0]:.3f} s of physics in {stepped[1]:.3f} s')
    if args.estimate:
        _estimate(suite.DESCRIPTION, states, instants)


def _record_sample_instants(emulator) -> list:
    """(SYNC counter, s): the instants (monotonic) the emulator sampled its body at for
    each SYNC it answered, as it goes (the probe listens in on EmulatorCore._on_sync)."""
    instants = []
    answer = emulator._on_sync

    def on_sync(counter, now, sync_s):
        instants.append((counter, sync_s))
        answer(counter, now, sync_s)
    emulator._on_sync = on_sync
    return instants


def _sampled_at(states, instants) -> np.ndarray:
    """s: each joint state's instant in the emulator (its SYNC's first answer at or after
    its stamp), NaN if none."""
    by_counter = {}
    for counter, sync_s in instants:
        by_counter.setdefault(counter, []).append(sync_s)
    out = []
    for s in states:
        after = [x for x in by_counter.get(s.sync_echo, ()) if s.stamp_s - 1e-3 <= x]
        out.append(min(after) if after else np.nan)
    return np.array(out)


def _estimate(description, states, instants) -> None:
    from snake_sim.core import terrain
    from snake_sim.core.model import SnakeModel
    model = SnakeModel.from_description(description)
    t = np.array([s.stamp_s for s in states])
    kept = t > t[-1] - 8.0
    t = t[kept]
    q, dq, tau = (np.array([getattr(s, name) for s in states])[kept]
                  for name in ('positions', 'velocities', 'efforts'))
    sampled = _sampled_at([s for s, k in zip(states, kept) if k], instants)
    steps = np.diff(t)
    print(f'ground from the last 8 s ({kept.sum()} joint states, SYNC interval '
          f'{1e3 * steps.mean():.1f} ms, jitter {1e3 * steps.std():.2f} ms):')
    if np.isfinite(sampled).all():
        true_steps = np.diff(sampled)
        from_data = np.diff(terrain.sample_instants(t, q, dq))
        print(f'  the intervals the means cover (the emulator\'s sample instants) against '
              f'the stamps\': {1e3 * np.sqrt(np.mean((steps - true_steps) ** 2)):.3f} ms RMS, '
              f'against terrain.sample_instants\': '
              f'{1e6 * np.sqrt(np.mean((from_data - true_steps) ** 2)):.1f} us RMS')
    runs = [('the estimator', t, {})]
    if np.isfinite(sampled).all():
        runs.append(('the estimator on the emulator\'s sample instants', sampled, {}))
    # The estimator without what issue 13's live chain added: the stamps taken for the
    # instants, a stamp interval of 1.5x the median a gap, every sample fitted alone and
    # alike, unresolved stretches too.
    runs.append(('without sample instants, gap rule, fit intervals, weights', t, {
        'sample_instants': lambda t, q, dq: np.asarray(t, dtype=float), 'GAP_FACTOR': 1.5,
        'FIT_INTERVAL_S': 0.0, 'WEIGHT_BY_INTERVAL': False, 'UNRESOLVED_FACTOR': np.inf}))
    for name, times, patch in runs:
        saved = {key: getattr(terrain, key) for key in patch}
        for key, value in patch.items():
            setattr(terrain, key, value)
        try:
            found = terrain.estimate_viscous_friction(model, times, q, dq, tau)
        finally:
            for key, value in saved.items():
                setattr(terrain, key, value)
        print(f'  {name}: C_T {found.c_t:.4g}, C_N {found.c_n:.4g} 1/s (true 1, 10), '
              f'R^2 {found.r_squared:.4f}, residual {found.rms_residual:.4g} N*m')


if __name__ == '__main__':
    main()
