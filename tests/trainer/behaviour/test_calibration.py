import numpy as np
import pytest

from trainer.behaviour.calibrate import TARGETS, choose_p, levels_for, load_table
from trainer.behaviour.rollouts import collect, episode_summary
from trainer.sim.envs import METAWORLD_TASKS


def test_choose_p_reads_the_envelope():
    grid = (0.0, 0.5, 1.0)
    # success 1.0 at p=0, 0.6 at p=0.5, 0.0 at p=1: linear pieces in between
    p = choose_p(grid, np.array([1.0, 0.6, 0.0]), targets=(0.3, 0.8, 1.0))
    np.testing.assert_allclose(p, [0.75, 0.25, 0.0])
    # a noisy rise is flattened (success never grows with p): 0.5 at p=0.5 stands for both
    p = choose_p(grid, np.array([0.5, 0.2, 0.4]), targets=(0.95, 0.05))
    np.testing.assert_allclose(p, [0.0, 1.0])
    p = choose_p(grid, np.array([1.0, 0.2, 0.4]), targets=(0.3,))
    np.testing.assert_allclose(p, [0.5 * (1 - 0.1 / 0.8) + 0.0], atol=1e-3)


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
