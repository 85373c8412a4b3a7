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
BRIDGE_MODULES = ('snake_hw_bridge', 'snake_hw_bridge.core.bridge', 'snake_hw_bridge.core.bridge_machine',
                  'snake_hw_bridge.core.emulator',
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


# snake_energy measures the same way for simulation and hardware: it needs neither.
ENERGY_FORBIDDEN = ('snake_sim', 'snake_gait', 'scipy.optimize')
ENERGY_MODULES = ('snake_energy.core.energy', 'snake_energy.core.tracking',
                  'snake_energy.core.energy_ledger', 'snake_energy.energy_monitor_node',
                  'snake_energy.record', 'snake_energy.report', 'snake_energy.bags.report')


@pytest.mark.parametrize('module', ENERGY_MODULES)
def test_the_energy_package_needs_neither_the_simulator_nor_the_gait(module):
    modules = loaded_after(f'import {module}')
    assert sorted(m for m in modules for f in ENERGY_FORBIDDEN
                  if m == f or m.startswith(f + '.')) == []


def entry_point_module(package: str, executable: str) -> str:
    from importlib.metadata import distribution
    (entry,) = [e for e in distribution(package).entry_points
                if e.group == 'console_scripts' and e.name == executable]
    return entry.value.split(':')[0]


def test_the_hardware_stack_never_imports_the_simulator():
    """Every process of ``start hardware record:=true`` (the robot computer's set)."""
    from snake_bringup import stacks
    specs = stacks.stack('hardware', record=True)
    assert {spec.package for spec in specs} == {'snake_gait', 'snake_hw_bridge', 'snake_energy'}
    for spec in specs:
        module = entry_point_module(spec.package, spec.executable)
        assert forbidden_in(loaded_after(f'import {module}')) == [], (spec, module)
