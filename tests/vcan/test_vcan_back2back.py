"""The bridge's back-to-back suite again, on real SocketCAN: vcan0 inside the VM.

The suite (``snake_hw_bridge/test/test_bridge_back2back.py``, class
``BridgeBackToBack``) takes its bus from class attributes, like python-can's
test/back2back_test.py; here bridge core, emulator and monitor each open their
own socket on vcan0, so every frame goes through the kernel. The suite's durations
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
# measured cost of a cycle. The rig skips missed cycles like a ROS timer, so a cycle
# may take the whole period: the set passed repeatedly at 30x (150 ms) with cycles
# measured at 146 ms in the guest on a quiet host (~1 ms on the host itself).
CYCLE_SHARE = 1.0
MIN_TIME_SCALE = 30.0
CALIBRATION_CYCLES = 12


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


def calibrated_time_scale() -> float:
    """The suite's stretch for this CPU: MIN_TIME_SCALE, or more when a control cycle
    on vcan0 (measured here, unpaced, the median of CALIBRATION_CYCLES) takes longer
    than the stretched period over CYCLE_SHARE, as on a loaded host."""
    if 'VCAN_TIME_SCALE' in os.environ:
        return float(os.environ['VCAN_TIME_SCALE'])
    config = suite.BusConfig('socketcan', CHANNEL, 1_000_000)
    with suite.ScaledRig(config, suite.DESCRIPTION, suite.PATIENT) as rig:
        # Enabled and holding a pose: setpoints, SYNC and feedback every cycle.
        rig.run_until(lambda: not any(m.stale for m in rig.bridge.modules), 60.0)
        suite.constant_trajectory(rig, suite.np.zeros(suite.N_JOINTS))
        costs = []
        for _ in range(CALIBRATION_CYCLES):
            start = time.perf_counter()
            rig.cycle()
            costs.append(time.perf_counter() - start)
    period_s = suite.PATIENT.period_s
    scale = max(MIN_TIME_SCALE, CYCLE_SHARE * statistics.median(costs) / period_s)
    print(f'vcan back-to-back: control cycle {statistics.median(costs) * 1e3:.0f} ms, '
          f'TIME_SCALE {scale:.0f}')
    return scale


class TestBridgeBackToBackVcan(suite.BridgeBackToBack):
    INTERFACE = 'socketcan'
    CHANNEL = CHANNEL
    TIME_SCALE = calibrated_time_scale()
