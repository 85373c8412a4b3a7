"""``report`` edge cases (issue 12, item 6): corrupted bags, bad outputs, impossible values."""
import random

import numpy as np
import pytest
from test_bag_report import GaitScript, write_bag

from snake_description import load_description
from snake_energy.bags.report import analyse, limit_warnings
from snake_energy.bags.series import JointStates
from snake_energy.report import main as report_main

LIMITS = load_description().limits


def _one_line_or_recovered(code, captured):
    if code == 2:
        lines = captured.err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith('report: error: '), captured.err
    else:
        assert code == 0 and 'report: warning: ' in captured.out, (code, captured)


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
@pytest.mark.parametrize('seed', range(1, 9))
def test_1000_flipped_bytes_give_one_line_or_a_recovered_report(tmp_path, capsys, storage, seed):
    bag = tmp_path / 'bag'
    write_bag(bag, storage, GaitScript([(0.0, 3.0)]), 8.0)
    data_file = next(p for p in bag.iterdir() if p.suffix in ('.mcap', '.db3'))
    data = bytearray(data_file.read_bytes())
    rng = random.Random(seed)
    for offset in rng.sample(range(len(data)), 1000):
        data[offset] ^= 1 << rng.randrange(8)
    data_file.write_bytes(bytes(data))
    code = report_main([str(bag), '--output', str(tmp_path / 'out')])
    _one_line_or_recovered(code, capsys.readouterr())


@pytest.mark.parametrize('make_output', [
    lambda tmp: (tmp / 'file').write_text('') or tmp / 'file',              # a file
    lambda tmp: (tmp / 'file').write_text('') or tmp / 'file' / 'report',   # under a file
], ids=['is_a_file', 'under_a_file'])
def test_an_unwritable_output_is_one_line_exit_2_before_the_work(tmp_path, capsys, monkeypatch,
                                                                 make_output):
    import snake_energy.report as cli

    def no_work(*args, **kwargs):
        raise AssertionError('analysed before checking the output')
    monkeypatch.setattr(cli, 'analyse', no_work)
    code = report_main([str(tmp_path / 'any_bag'), '--output', str(make_output(tmp_path))])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and err[0].startswith('report: error: --output')


def _joints(position=0.1, velocity=1.0, effort=1.0):
    n = 3
    return JointStates(np.arange(n), ('a', 'b', 'c'), np.full((n, 2), position),
                       np.full((n, 2), velocity), np.full((n, 2), effort))


@pytest.mark.parametrize('field, value', [
    ('position', 3.0), ('velocity', 60.0), ('effort', 1000.0)])
def test_values_beyond_the_limits_are_warned(field, value):
    warnings = limit_warnings(_joints(**{field: value}), LIMITS)
    assert len(warnings) == 1 and f'/joint_states {field}' in warnings[0]
    assert 'beyond the joint limit' in warnings[0]


def test_values_within_the_limits_are_not_warned():
    assert limit_warnings(_joints(), LIMITS) == ()


def test_an_effort_of_1000_nm_is_in_the_report_warnings(tmp_path, monkeypatch):
    """The measured case: 1000 N*m (250x the limit) gave P_in -31.5 W, no warning."""
    import test_bag_report as fixture
    monkeypatch.setattr(fixture, 'DAMPING', 1000.0 / (2 * fixture.ALPHA * 3.0))
    bag = tmp_path / 'bag'
    write_bag(bag, 'mcap', GaitScript([(0.0, 3.0)]), 8.0)
    report = analyse(bag)[0].as_dict()
    assert any('/joint_states effort' in w and 'beyond the joint limit' in w
               for w in report['warnings'])
