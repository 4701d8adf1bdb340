import numpy as np
import pytest

from trainer.behaviour.calibrate import TARGETS, choose_p, isotonic_decreasing, levels_for, load_table
from trainer.behaviour.rollouts import collect, episode_summary
from trainer.sim.envs import METAWORLD_TASKS


def test_isotonic_fit_pools_violators():
    # 0.2 then 0.4 rises: both become their mean 0.3; already non-increasing values stay
    np.testing.assert_allclose(isotonic_decreasing([0.5, 0.2, 0.4]), [0.5, 0.3, 0.3])
    np.testing.assert_allclose(isotonic_decreasing([1.0, 0.6, 0.0]), [1.0, 0.6, 0.0])
    np.testing.assert_allclose(isotonic_decreasing([0.1, 0.3, 0.5]), [0.3, 0.3, 0.3])


def test_choose_p_reads_the_isotonic_fit():
    grid = (0.0, 0.5, 1.0)
    # success 1.0 at p=0, 0.6 at p=0.5, 0.0 at p=1: linear pieces in between
    p = choose_p(grid, np.array([1.0, 0.6, 0.0]), targets=(0.3, 0.8, 1.0))
    np.testing.assert_allclose(p, [0.75, 0.25, 0.0])
    # a noisy rise is pooled: the fit is (1, 0.3, 0.3), so 0.3 is reached at p = 1 already
    np.testing.assert_allclose(choose_p(grid, np.array([1.0, 0.2, 0.4]), targets=(0.3,)), [1.0])
    with pytest.raises(ValueError, match="ascending"):
        choose_p(grid, np.array([1.0, 0.6, 0.0]), targets=(0.8, 0.3))


def test_door_open_levels_stay_apart_from_the_expert():
    """door-open's measured curve (32 episodes a point): the old running minimum put level 2 at
    p = 0.03, half the data the expert's. By hand: the isotonic fit pools (0.594, 0.688, 0.688) to
    0.656 and (0.125, 0.188) to 0.156; the expert's 0.719 caps level 2's target at 0.619, reached
    between p = 0.5 (0.656) and 0.6 (0.531): p = 0.5 + 0.1 x 0.0375 / 0.125 = 0.53; level 1 (0.40)
    between p = 0.6 and 0.7: 0.6 + 0.1 x 0.131 / 0.375 = 0.635; level 0 (0.05) between 0.75 (0.156)
    and 0.8 (0.031): 0.75 + 0.05 x 0.106 / 0.125 = 0.7925."""
    grid = (0.0, 0.2, 0.4, 0.5, 0.6, 0.7, 0.75, 0.8, 0.85, 0.9, 0.95, 1.0)
    success = np.array([0.7188, 0.5938, 0.6875, 0.6875, 0.5312, 0.125, 0.1875, 0.0312, 0, 0, 0, 0])
    np.testing.assert_allclose(choose_p(grid, success), [0.7925, 0.635, 0.53, 0.0], atol=2e-3)
    # the levels are four distinct p, at least MIN_GAP apart even when the curve is flat
    flat = choose_p(grid, np.array([1.0] * 11 + [0.0]))
    assert all(a - b >= 0.05 - 1e-9 for a, b in zip(flat, flat[1:])), flat


def test_shipped_table_covers_every_task_with_ordered_levels():
    table = load_table()
    assert set(table) == set(METAWORLD_TASKS)
    for task, entry in table.items():
        assert entry["horizon"] == 250
        p = entry["p_random"]
        assert len(p) == len(TARGETS) and all(a >= b for a, b in zip(p, p[1:])), task


@pytest.mark.slow
def test_calibrated_levels_separate():
    levels = levels_for("button-press-v3", 250)
    r = collect("button-press-v3", 250, [levels[0], levels[3]], 8, seed=99, workers=2)
    s = episode_summary(r)
    worst, best = s["success"][r["level"] == 0].mean(), s["success"][r["level"] == 1].mean()
    assert best - worst >= 0.5, (worst, best)
    assert s["return"][r["level"] == 1].mean() > s["return"][r["level"] == 0].mean()
