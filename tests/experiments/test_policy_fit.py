"""`experiments.policy_fit`: action distances split by the step's place in its episode, and the
recorded observations and actions of an Evaluator's act in the order it was asked."""

import numpy as np
import pytest

from experiments.policy_fit import STEP_BINS, bin_labels, distance_by_step, recording


def test_distance_by_step_averages_the_squared_distance_within_each_step_bin():
    step = np.array([0, 3, 8, 20, 200, 500])
    a = np.zeros((6, 2))
    b = np.array([[1.0, 0.0], [0.0, 3.0], [1.0, 1.0], [2.0, 0.0], [0.0, 0.0], [0.0, 2.0]])
    out = distance_by_step(a, b, step)
    assert len(out) == len(STEP_BINS) - 1 == len(bin_labels())
    assert out[0] == (2, 5.0)  # steps 0 and 3: (1 + 9) / 2
    assert out[1] == (1, 2.0)  # step 8
    assert out[2] == (1, 4.0)  # step 20
    assert out[3][0] == 0 and np.isnan(out[3][1])  # no state at steps 32-63
    assert out[-1] == (2, 2.0)  # steps 200 and 500 in the last, open bin: (0 + 4) / 2
    assert bin_labels()[0] == "0-7" and bin_labels()[-1] == "128+"


def test_recording_keeps_each_batch_and_the_actions_given_for_it_in_order():
    wrapped, seen = recording(lambda obs: obs * 2)
    first = np.ones((3, 4))
    given = wrapped(first)
    assert np.array_equal(given, first * 2)
    first[:] = 5  # the caller reuses its arrays
    given[:] = 7
    wrapped(np.zeros((3, 4)))
    assert len(seen) == 2
    assert (seen[0][0] == 1).all() and (seen[0][1] == 2).all()
    assert (seen[1][0] == 0).all() and (seen[1][1] == 0).all()


@pytest.mark.sim
def test_level_actors_are_the_shipped_levels_by_level_and_a_task_without_them_is_refused():
    from experiments.policy_fit import level_actors

    actors = level_actors("Hopper-v5")
    assert sorted(actors) == [0, 1, 2, 3]
    assert all(a.deterministic for a in actors.values())
    with pytest.raises(ValueError, match="no shipped levels for 'reach-v3'"):
        level_actors("reach-v3")
