"""The installed ``simulate`` executable (what ``ros2 run snake_sim simulate`` runs)."""
import json
import math
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

SIMULATE = (Path(__file__).resolve().parents[2] / 'ros2_ws' / 'install' / 'snake_sim' / 'lib' / 'snake_sim'
            / 'simulate')
FAST = ['--alpha', '0.5', '--omega', '6', '--duration', '3.2']
REQUIRED_KEYS = ('speed', 'heading_rate', 'power_in', 'power_loss', 'kinetic_energy', 'loss_ratio',
                 'cost_of_transport', 'tow_efficiency', 'tracking_error_rms', 'energy_balance_residual',
                 'periods_averaged', 'wall_time')


def simulate(*args, timeout=60):
    if not os.access(SIMULATE, os.X_OK):
        pytest.fail(f'{SIMULATE} is missing: run `make build`')
    return subprocess.run([str(SIMULATE), *args], capture_output=True, text=True, timeout=timeout)


def test_json_output_has_the_contract_keys_in_si_units():
    done = simulate(*FAST, '--json')
    assert done.returncode == 0, done.stderr
    figures = json.loads(done.stdout)
    assert set(REQUIRED_KEYS) <= set(figures)
    assert figures['periods_averaged'] == 1 and isinstance(figures['periods_averaged'], int)
    assert figures['speed'] > 0.1                      # m/s, towards the head
    assert figures['power_loss'] > 0 and figures['kinetic_energy'] > 0
    assert math.isclose(figures['loss_ratio'], figures['power_loss'] / figures['kinetic_energy'])
    weight = 9 * 0.4 * 9.80665          # the description's g (environment.gravity)
    assert math.isclose(figures['cost_of_transport'], figures['power_in'] / (weight * figures['speed']))
    assert figures['energy_balance_residual'] < 1e-6
    assert figures['tracking_error_rms'] < 1e-12       # kinematic mode tracks exactly
    assert figures['turning_radius'] is None           # straight gait: infinite radius as null


def test_servo_coulomb_with_overrides(tmp_path):
    out = tmp_path / 'run.npz'
    done = simulate('--links', '4', '--link-length', '0.2', '--link-mass', '1.0', '--mode', 'servo',
                    '--friction', 'coulomb', '--gamma', '0.1', '--omega', '6', '--duration', '3.2',
                    '--trajectory', str(out), '--json')
    assert done.returncode == 0, done.stderr
    figures = json.loads(done.stdout)
    assert figures['tracking_error_rms'] > 0 and figures['heading_rate'] != 0
    with np.load(out) as data:
        assert data['joint_positions'].shape == (3201, 3)
        assert data['t'][-1] == pytest.approx(3.2)
        assert np.all(data['power_loss'] >= 0)


def test_csv_trajectory(tmp_path):
    out = tmp_path / 'run.csv'
    done = simulate(*FAST, '--trajectory', str(out))
    assert done.returncode == 0, done.stderr
    assert 'speed' in done.stdout and 'm/s' in done.stdout
    header = out.read_text().splitlines()[0].split(',')
    assert header[:4] == ['t', 'base_x', 'base_y', 'base_heading'] and 'joint_torques_8' in header
    data = np.loadtxt(out, delimiter=',', skiprows=1)
    assert data.shape == (3201, len(header))


BAD_OPTIONS = [
    ['--links', '1'], ['--mode', 'fly'], ['--duration', '-1'], ['--ct', 'abc'], ['--duration', '2'],
    ['--trajectory', 'out.txt'], ['--surface', 'ice'], ['--bogus'], ['--omega', 'nan'],
    ['--skip-periods', '1'],
]


def test_bad_options_give_one_line_and_exit_code_2():
    # Started together: each is a separate process; failing fast matters, not order.
    procs = [subprocess.Popen([str(SIMULATE), *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True) for args in BAD_OPTIONS]
    for args, proc in zip(BAD_OPTIONS, procs):
        stdout, stderr = proc.communicate(timeout=60)
        assert proc.returncode == 2, (args, stderr)
        assert stdout == '', args
        lines = stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith('simulate: error: '), (args, stderr)
