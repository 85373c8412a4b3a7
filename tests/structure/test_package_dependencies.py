"""The packages' arrows point down: the robot's bridge never pulls in the simulator.

Each check imports in a fresh interpreter (the test process has imported everything)
and lists what came with it. The robot computer runs ``snake_hw_bridge``; the
hardware-in-the-loop body is a plug-in that ``snake_sim`` registers
(entry-point group ``snake_hw_bridge.emulator_bodies``), found only when asked for.
"""
import subprocess
import sys

import pytest

# What the robot's bridge must not load: the simulator, scipy's optimiser, matplotlib.
FORBIDDEN = ('snake_sim', 'scipy.optimize', 'matplotlib')
BRIDGE_MODULES = ('snake_hw_bridge', 'snake_hw_bridge.core.bridge', 'snake_hw_bridge.core.emulator',
                  'snake_hw_bridge.core.loopback', 'snake_hw_bridge.bridge_node',
                  'snake_hw_bridge.emulator_node', 'snake_hw_bridge.loopback_node')


def loaded_after(code: str) -> set[str]:
    """Top-level and dotted names in sys.modules after running ``code`` in a new interpreter."""
    probe = f'{code}\nimport sys\nprint("\\n".join(sys.modules))'
    result = subprocess.run([sys.executable, '-c', probe], capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 0, result.stderr
    return set(result.stdout.split())


def forbidden_in(modules: set[str]) -> list[str]:
    return sorted(m for m in modules for f in FORBIDDEN if m == f or m.startswith(f + '.'))


@pytest.mark.parametrize('module', BRIDGE_MODULES)
def test_the_bridge_does_not_import_the_simulator(module):
    assert forbidden_in(loaded_after(f'import {module}')) == []


def test_the_servo_body_needs_no_plug_in():
    modules = loaded_after('from snake_description.description import load_description\n'
                           'from snake_hw_bridge.core.emulator import make_body\n'
                           "make_body('servo', load_description())")
    assert forbidden_in(modules) == []


def test_the_dynamics_body_comes_from_the_simulator_plug_in():
    modules = loaded_after(
        'from snake_description.description import load_description\n'
        'from snake_hw_bridge.core.emulator import body_models, make_body\n'
        "assert body_models() == ('servo', 'dynamics'), body_models()\n"
        "body = make_body('dynamics', load_description(), physics_rate_hz=500.0)\n"
        "assert type(body).__module__ == 'snake_sim.emulator_body', type(body)")
    assert 'snake_sim.emulator_body' in modules
