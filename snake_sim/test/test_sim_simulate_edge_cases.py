"""``simulate`` edge cases (issue 12, item 6): one line and an exit code, before the run."""
import pytest

from snake_sim import simulate as cli


@pytest.fixture
def no_run(monkeypatch):
    """Fails the test if the rollout starts: the refusal must come first."""
    def refuse(*args, **kwargs):
        raise AssertionError('the run started')
    monkeypatch.setattr(cli, 'simulate', refuse)


def run(capsys, *argv):
    code = cli.main(list(argv))
    err = capsys.readouterr().err
    return code, err


@pytest.mark.parametrize('argv, text', [
    (['--link-length', '1e300'], '--link-length: must be in'),
    (['--link-mass', '1e300'], '--link-mass: must be in'),
    (['--links', '3000'], '--links: must be in'),
    (['--alpha', '100'], 'beyond the joint limit'),
    (['--alpha', '0.7', '--gamma', '0.3'], 'beyond the joint limit'),
    (['--duration', '1e9'], 'beyond the limit'),
    (['--dt', '1e-12'], 'beyond the limit'),
])
def test_refused_before_the_run_in_one_line(capsys, no_run, argv, text):
    code, err = run(capsys, *argv)
    assert code == 2
    assert err.count('\n') == 1 and err.startswith('simulate: error: ') and text in err


def test_an_unwritable_trajectory_is_found_before_the_run(capsys, no_run, tmp_path):
    blocker = tmp_path / 'a_file'
    blocker.write_text('')
    code, err = run(capsys, '--trajectory', str(blocker / 'out.npz'))
    assert code == 2 and err.count('\n') == 1 and 'cannot write' in err


def test_ctrl_c_exits_130_in_one_line(capsys, monkeypatch):
    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt
    monkeypatch.setattr(cli, 'simulate', interrupted)
    code, err = run(capsys)
    assert code == 130 and err == 'simulate: interrupted\n'


def test_beyond_limits_and_force_are_the_ways_through(capsys, monkeypatch):
    calls = []

    def stop(*args, **kwargs):
        calls.append(kwargs)
        raise KeyboardInterrupt        # got as far as the run: enough
    monkeypatch.setattr(cli, 'simulate', stop)
    assert run(capsys, '--alpha', '100', '--allow-beyond-limits')[0] == 130
    assert run(capsys, '--duration', '1e9', '--force')[0] == 130
    assert len(calls) == 2


@pytest.mark.parametrize('argv', [['--ct', '1e9'], ['--omega', '1e6', '--duration', '7']])
def test_a_diverged_kinematic_run_says_so_and_exits_1(capsys, argv):
    code, err = run(capsys, *argv)
    assert code == 1 and 'diverged' in err and err.count('\n') == 1
