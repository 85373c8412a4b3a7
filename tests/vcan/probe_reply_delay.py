"""In the vcan VM: how long after each SYNC the emulator's FEEDBACK answers come back.

Runs the back-to-back suite's rig on vcan0 at the suite's calibrated TIME_SCALE:
enabled for 40 cycles, then with module 3 silent for 60, then cleared for 60. Per
phase it prints the delay from each SYNC to the last FEEDBACK answering it (bus time
stamps at the rig's monitor) and what bridge and emulator say (``rig_summary``).
docs/vcan_tests.md quotes it: a delay that grows cycle by cycle is an emulator
falling behind. Run it in the guest from the repository root::

    SNAKE_VCAN_SESSION=1 tools/in_env python tests/vcan/vm_run.py --cpus 2 \\
        --cached .venv --cached ros2_ws/build --cached ros2_ws/install -- \\
        python tests/vcan/probe_reply_delay.py
"""
from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import test_vcan_back2back as vcan  # noqa: E402  (a test module, loaded by path)

suite = vcan.suite
proto = suite.proto
ZEROS = suite.np.zeros(suite.N_JOINTS)


def reply_delays(rig, cycles: int, stream: bool) -> list[float]:
    """s from each SYNC of ``cycles`` paced cycles to the last FEEDBACK answering it."""
    first = len(rig.cycle_times)

    def done():
        if stream:
            suite.constant_trajectory(rig, ZEROS)
        return len(rig.cycle_times) - first >= cycles
    rig.run_until(done, 600.0)
    sent, answered = {}, {}
    for frame in rig.monitored():
        if frame.is_error_frame:
            continue
        try:
            record = rig.bridge.protocol.decode(frame)
        except proto.FrameError:
            continue
        if isinstance(record, proto.Sync):
            sent[record.counter] = frame.timestamp
        elif isinstance(record, proto.Feedback):
            answered.setdefault(record.sync_echo, []).append(frame.timestamp)
    return [max(answered[c]) - t for c, t in sent.items() if c in answered]


def main() -> None:
    scale = vcan.TestBridgeBackToBackVcan.TIME_SCALE
    config = suite.BusConfig('socketcan', vcan.CHANNEL, 1_000_000)
    with suite.ScaledRig(config, suite.DESCRIPTION, suite.scaled_settings(suite.FAST, scale),
                         None, watchdog_timeout_s=suite.PATIENT_FIRMWARE_S * scale,
                         servo=suite.scaled_servo(scale), time_scale=scale) as rig:
        suite.reporting(rig)
        suite.constant_trajectory(rig, ZEROS)
        rig.run_until(lambda: all(s is proto.ModuleState.ENABLED
                                  for s in rig.emulator.states.values()), suite.WAIT_S)
        rig.monitored()
        for label, faults, cycles, stream in (
                ('enabled', suite.FaultInjection(), 40, True),
                ('module 3 silent', suite.FaultInjection(silent=frozenset({3})), 60, True),
                ('cleared', suite.FaultInjection(), 60, False)):
            rig.emulator.set_faults(faults)
            delays = [round(d * 1e3) for d in reply_delays(rig, cycles, stream)]
            print(f'{label}: TIME_SCALE {scale:.0f}, period {rig.period_s * 1e3:.0f} ms, '
                  f'{len(delays)} SYNCs answered; reply delay ms, first ten {delays[:10]}, '
                  f'last ten {delays[-10:]}', flush=True)
        print(suite.rig_summary(rig))


if __name__ == '__main__':
    main()
