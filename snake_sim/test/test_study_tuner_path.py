"""``study tuner-path``: a tuner history from a bag drawn over the model's power map.

The bag is written here with rosbags (through BagWriter), as ``record`` writes the
tuner's latched ``/gait_tuner/history``; the robot is a cheap one (4 links, coarse
step) so that the map's rollouts take seconds.
"""
import json

import numpy as np
import pytest

from snake_description import interface
from snake_energy.bags import BagWriter
from snake_energy.bags.reader import TYPESTORE
from snake_sim import study
from snake_sim.study_core.cases import RolloutCase
from snake_sim.study_core.optimize import solve_omega_for_speed
from snake_sim.study_core.sweeps import Evaluator

T0_NS = 1_700_000_000_000_000_000
ROBOT = ['--links', '4', '--link-length', '0.1', '--link-mass', '0.4', '--ct', '1', '--cn', '10',
         '--dt', '2e-3', '--periods', '1']
CHEAP = RolloutCase(n_links=4, link_length=0.1, link_mass=0.4, c_t=1.0, c_n=10.0, alpha=0.5,
                    beta=0.8, gamma=0.0, omega=1.0, dt=2e-3, periods=1)
SPEED = 0.03    # m/s
# (alpha, beta, gamma, omega, power_in, speed, cost); the second sits on the 3 x 3 map's
# middle node (the tuner's trust region alpha 0.1..0.75, beta 0.3..1.6).
TRIALS = [(0.7, 0.8, 0.0, 1.0, 0.30, 0.031, 0.28),
          (0.425, 0.95, 0.0, 1.0, 0.20, 0.029, 0.21),
          (0.5, 1.1, 0.0, 1.0, 0.18, 0.030, 0.18),
          (0.45, 1.2, 0.0, 1.0, 0.19, 0.030, 0.19)]


def history_message(trials):
    layout = interface.TUNER_TRIAL_LAYOUT
    dim = TYPESTORE.types['std_msgs/msg/MultiArrayDimension']
    array = TYPESTORE.types['std_msgs/msg/Float64MultiArray']
    msg = array(layout=TYPESTORE.types['std_msgs/msg/MultiArrayLayout'](
        dim=[dim(label='trial', size=len(trials), stride=len(trials) * len(layout)),
             dim(label=','.join(layout), size=len(layout), stride=len(layout))], data_offset=0),
        data=np.array([v for t in trials for v in t], dtype=np.float64))
    return TYPESTORE.serialize_cdr(msg, 'std_msgs/msg/Float64MultiArray')


def write_bag(path, messages):
    with BagWriter(path, 'mcap') as bag:
        bag.add_topic(interface.TUNER_HISTORY_TOPIC, 'std_msgs/msg/Float64MultiArray')
        for k, trials in enumerate(messages):
            bag.write(interface.TUNER_HISTORY_TOPIC, T0_NS + k * 10**9, history_message(trials))
    return path


@pytest.mark.slow
def test_the_run_is_drawn_over_the_power_the_model_needs_at_the_target_speed(tmp_path, capsys):
    # The history is latched and grows: the last message holds every trial.
    bag = write_bag(tmp_path / 'bag', [TRIALS[:2], TRIALS])
    out = tmp_path / 'out'
    assert study.main(['tuner-path', '--bag', str(bag), '--speed', str(SPEED), '--grid', '3',
                       '--output', str(out), '--no-cache', '--quiet', *ROBOT]) == 0
    assert 'best trial 3' in capsys.readouterr().out
    result = json.loads((out / 'tuner_path.json').read_text())
    rows, meta = result['rows'], result['meta']
    layout = interface.TUNER_TRIAL_LAYOUT
    assert [tuple(r[k] for k in layout) for r in rows] == TRIALS     # all, in order
    assert [r['best_so_far_cost'] for r in rows] == [0.28, 0.21, 0.18, 0.18]
    power = np.array(meta['map']['power_at_speed'])
    assert power.shape == (3, 3) and np.all(np.isfinite(power) & (power > 0))
    assert meta['map']['alphas'] == pytest.approx([0.1, 0.425, 0.75])
    assert rows[1]['model_power_at_speed'] == pytest.approx(power[1, 1], rel=1e-12)
    assert meta['map_least']['power_at_speed'] == pytest.approx(power.min())
    assert (out / 'tuner_path.png').stat().st_size > 10_000
    # Independently: the shape at the omega that reaches the target speed needs the map's
    # power (the map scales one rollout at the best trial's omega, 1 rad/s, by
    # (V / V_rollout)^2; that omega reaches 0.028 m/s here, 7 % short). Unscaled, the
    # rollout's own P_in is 13 % lower; at omega 3 rad/s the scaling is 20 % high.
    solved = solve_omega_for_speed(Evaluator(), CHEAP.with_gait(alpha=0.425, beta=0.95), SPEED)
    assert solved.converged
    assert solved.figures['power_in'] == pytest.approx(power[1, 1], rel=0.02)


def test_a_bag_without_the_tuner_history_is_refused_with_the_topic_named(tmp_path, capsys):
    bag = tmp_path / 'bag'
    with BagWriter(bag, 'mcap') as writer:
        writer.add_topic('/joint_states', 'sensor_msgs/msg/JointState')
    assert study.main(['tuner-path', '--bag', str(bag), '--output', str(tmp_path / 'out'),
                       '--quiet']) == 2
    error = capsys.readouterr().err.strip()
    assert error.count('\n') == 0 and interface.TUNER_HISTORY_TOPIC in error
    assert not (tmp_path / 'out').exists()


def test_a_history_of_another_layout_is_refused(tmp_path, capsys):
    layout = interface.TUNER_TRIAL_LAYOUT
    with pytest.MonkeyPatch.context() as patch:       # an older tuner: no cost column
        patch.setattr(interface, 'TUNER_TRIAL_LAYOUT', layout[:6])
        bag = write_bag(tmp_path / 'bag', [[t[:6] for t in TRIALS]])
    assert study.main(['tuner-path', '--bag', str(bag), '--quiet',
                       '--output', str(tmp_path / 'out')]) == 2
    assert 'columns' in capsys.readouterr().err
