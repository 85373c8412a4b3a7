"""The executables that moved into snake_energy keep their old names.

Users' scripts run ``ros2 run snake_sim record|report`` and ``ros2 run snake_gait
energy_monitor``; each old name must start the same program as the new one, and
the old Python import paths must give the same module objects.
"""
from __future__ import annotations

import importlib
import subprocess

import pytest

from conftest import installed_executable

MOVED = [('snake_sim', 'record'), ('snake_sim', 'report'), ('snake_gait', 'energy_monitor')]


@pytest.mark.parametrize('package,executable', [m for m in MOVED if m[1] != 'energy_monitor'])
def test_an_old_cli_name_runs_the_moved_program(ros_env, package, executable):
    def run(pkg):
        return subprocess.run([str(installed_executable(pkg, executable)), '--help'],
                              env=ros_env, capture_output=True, text=True, timeout=120)
    old, new = run(package), run('snake_energy')
    assert old.returncode == new.returncode == 0, old.stderr + new.stderr
    assert old.stdout == new.stdout and f'usage: {executable}' in new.stdout


def test_the_old_energy_monitor_name_starts_the_monitor(launch_node):
    monitor = launch_node('snake_gait', 'energy_monitor')
    monitor.wait_for_output(r'\[energy_monitor\]: energy_monitor: window', timeout=60)
    assert monitor.stop() == 0, monitor.output()


@pytest.mark.parametrize('old,new', [
    ('snake_sim.bags', 'snake_energy.bags'),
    ('snake_sim.bags.reader', 'snake_energy.bags.reader'),
    ('snake_sim.bags.report', 'snake_energy.bags.report'),
    ('snake_sim.record', 'snake_energy.record'),
    ('snake_sim.report', 'snake_energy.report'),
    ('snake_sim.cli_types', 'snake_description.cli_types'),
    ('snake_sim.core.energy_ledger', 'snake_energy.core.energy_ledger'),
    ('snake_gait.core.energy', 'snake_energy.core.energy'),
    ('snake_gait.core.tracking', 'snake_energy.core.tracking'),
    ('snake_gait.energy_monitor_node', 'snake_energy.energy_monitor_node'),
])
def test_an_old_import_path_is_the_moved_module(old, new):
    assert importlib.import_module(old) is importlib.import_module(new)
