"""The bridge's back-to-back suite again, on real SocketCAN: vcan0 inside the VM.

The suite (``snake_hw_bridge/test/test_bridge_back2back.py``, class
``BridgeBackToBack``) takes its bus from class attributes, like python-can's
test/back2back_test.py; here bridge core, emulator and monitor each open their
own socket on vcan0, so every frame goes through the kernel. Only the suite's tests
marked ``kernel_can`` run here (what the kernel decides: frames through its sockets,
the BCM heartbeat and its end with the socket, error frames); the others are the
bridge's logic, proven on the host's virtual bus. The suite's durations
are stretched by ``TIME_SCALE`` for the emulated CPU: calibrated once per session
from the measured cost of a control cycle (``VCAN_TIME_SCALE`` overrides it).
"""
from __future__ import annotations

import importlib.util
import os
import statistics
import time
from pathlib import Path

import pytest

SUITE_PATH = (Path(__file__).resolve().parents[2] / 'snake_hw_bridge' / 'test'
              / 'test_bridge_back2back.py')
CHANNEL = 'vcan0'
# The suite's control period (5 ms) times the scale should be CYCLE_SHARE times the
# measured round trip of a control cycle: the bridge's cycle and the emulator's answer
# to its SYNC (FEEDBACK from every module), which share one Python process. The rig
# skips missed cycles like a ROS timer, but the emulator answers every SYNC: calibrated
# on the bridge's cycle alone (146-214 ms in the guest), the emulator's answers fell
# further behind each cycle (0.7 s -> 6.3 s over 160 cycles, measured in the guest) until
# they were too old for the bridge to accept and a module that came back stayed stale
# (CI, stops 13 and 14). The headroom covers the 50 Hz kernel heartbeat each process reads.
CYCLE_SHARE = 1.25
MIN_TIME_SCALE = 30.0
CALIBRATION_CYCLES = 12
ROUND_TRIP_TIMEOUT_S = 60.0


def _load_suite():
    # The suite lives in a test directory, not a package: load it by path.
    spec = importlib.util.spec_from_file_location('snake_hw_bridge_back2back_suite', SUITE_PATH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


suite = _load_suite()
# The suite's deadlines times TIME_SCALE: a failing wait must end (with its message)
# before pytest's timeout does.
pytestmark = pytest.mark.timeout(1200)


def round_trip_s(rig) -> float:
    """s from the start of one unpaced control cycle to the last module's FEEDBACK that
    answers its SYNC, as the rig's monitor sees it."""
    rig.monitored()
    start = time.perf_counter()
    rig.cycle()
    sync, waiting = rig.bridge.last_sync, {m.node_id for m in rig.bridge.modules if m.joint}
    deadline = time.monotonic() + ROUND_TRIP_TIMEOUT_S
    while waiting and time.monotonic() < deadline:
        msg = rig.monitor.get_message(timeout=0.01)
        if msg is None or msg.is_error_frame:
            continue
        try:
            record = rig.bridge.protocol.decode(msg)
        except suite.proto.FrameError:
            continue
        if isinstance(record, suite.proto.Feedback) and record.sync_echo == sync:
            waiting.discard(record.node_id)
    assert not waiting, f'no FEEDBACK answering SYNC {sync} from modules {sorted(waiting)}'
    return time.perf_counter() - start


def calibrated_time_scale() -> float:
    """The suite's stretch for this CPU: MIN_TIME_SCALE, or more when a control cycle's
    round trip on vcan0 (measured here, unpaced, the median of CALIBRATION_CYCLES) over
    CYCLE_SHARE takes longer than the stretched period, as on a loaded host."""
    if 'VCAN_TIME_SCALE' in os.environ:
        return float(os.environ['VCAN_TIME_SCALE'])
    config = suite.BusConfig('socketcan', CHANNEL, 1_000_000)
    # Measured with the servos the suite runs at the least scale.
    with suite.ScaledRig(config, suite.DESCRIPTION, suite.PATIENT,
                         servo=suite.scaled_servo(MIN_TIME_SCALE)) as rig:
        # Enabled and holding a pose: setpoints, SYNC and feedback every cycle.
        rig.run_until(lambda: not any(m.stale for m in rig.bridge.modules), 60.0)
        costs = []
        for _ in range(CALIBRATION_CYCLES):
            suite.constant_trajectory(rig, suite.np.zeros(suite.N_JOINTS))
            costs.append(round_trip_s(rig))
    period_s = suite.PATIENT.period_s
    scale = max(MIN_TIME_SCALE, CYCLE_SHARE * statistics.median(costs) / period_s)
    print(f'vcan back-to-back: control cycle round trip {statistics.median(costs) * 1e3:.0f} ms, '
          f'TIME_SCALE {scale:.0f}')
    return scale


class TestBridgeBackToBackVcan(suite.BridgeBackToBack):
    INTERFACE = 'socketcan'
    CHANNEL = CHANNEL
    TIME_SCALE = calibrated_time_scale()
