"""IntervalMeans (snake_description.interval_means): what FEEDBACK and /joint_states mean."""
import numpy as np
import pytest

from snake_description.interval_means import IntervalMeans


def test_an_interval_ending_between_steps_takes_its_share_of_the_next_one():
    """Steps of 1 ms at a constant 2 rad/s, 0.5 N*m; an interval closed 0.4 ms after the
    third step counts 3.4 ms, the next one starts 0.4 ms into the fourth step: the means
    stay exact and the work account is the steps' own."""
    means = IntervalMeans(1)
    for _ in range(3):
        means.add(1e-3, [2.0], [0.5])
    velocity, effort = means.take_at(0.4e-3, [2.0], [0.5])
    assert velocity == pytest.approx([2.0]) and effort == pytest.approx([0.5])
    means.add(1e-3, [4.0], [1.0])            # the fourth step: 0.6 ms of it in this interval
    velocity, _ = means.take()
    assert velocity == pytest.approx([(1e-3 * 4.0 - 0.4e-3 * 2.0) / 0.6e-3])
    assert means.work_j == pytest.approx(3 * 1e-3 * 2.0 * 0.5 + 1e-3 * 4.0 * 1.0)
    assert means.time_s == pytest.approx(4e-3)
    # Closed before the last step's end (a tick ran past the SYNC): that stretch moves on.
    means.add(1e-3, [1.0], [0.0])
    velocity, _ = means.take_at(-0.5e-3, [1.0], [0.0])
    np.testing.assert_allclose(velocity, [1.0])
