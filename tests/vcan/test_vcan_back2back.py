"""The bridge's back-to-back suite again, on real SocketCAN: vcan0 inside the VM.

The suite (``snake_hw_bridge/test/test_bridge_back2back.py``, class
``BridgeBackToBack``) takes its bus from class attributes, like python-can's
test/back2back_test.py; here bridge core, emulator and monitor each open their
own socket on vcan0, so every frame goes through the kernel. The suite's durations
are stretched by ``TIME_SCALE`` for the emulated CPU (``VCAN_TIME_SCALE``, default 30).
"""
from __future__ import annotations

import importlib.util
import os
from pathlib import Path

SUITE_PATH = (Path(__file__).resolve().parents[2] / 'snake_hw_bridge' / 'test'
              / 'test_bridge_back2back.py')


def _load_suite():
    # The suite lives in a test directory, not a package: load it by path.
    spec = importlib.util.spec_from_file_location('snake_hw_bridge_back2back_suite', SUITE_PATH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


suite = _load_suite()


class TestBridgeBackToBackVcan(suite.BridgeBackToBack):
    INTERFACE = 'socketcan'
    CHANNEL = 'vcan0'
    # One bridge plus emulator cycle takes ~65 ms on the guest's emulated CPU (~1 ms on
    # the host): 200 Hz / 30 = 6.7 Hz control leaves it half of each 150 ms period.
    TIME_SCALE = float(os.environ.get('VCAN_TIME_SCALE', '30'))
