"""`experiments.diagnostics`: the within-level shuffle keeps each level's weights and moves them
only among that level's segments (or a level's in one start bin); the rank agreement is taken within each level;
the by-start views split by level and start bin, and by the step's place in its episode; the best
level's weights and the return summarised per budget of steps."""

import numpy as np

from experiments.diagnostics import (
    STEP_BINS,
    best_level_weights,
    mean_by_level_start,
    rank_agreement,
    shuffle_groups,
    shuffled_within,
    state_separability,
)


def test_shuffle_keeps_each_levels_weights_and_moves_them_within_it():
    rng = np.random.default_rng(1)
    level = np.repeat([0, 1, 2, 3], 50)
    rng.shuffle(level)
    w = np.repeat(rng.exponential(size=200)[:, None], 64, axis=1)  # segment weights, (K, T)
    before = w.copy()
    out = shuffled_within(w, level, np.random.default_rng(0))

    assert out.shape == w.shape
    assert (out == out[:, :1]).all()  # each segment's steps still share one weight
    for lv in range(4):
        rows = level == lv
        assert sorted(out[rows, 0]) == sorted(w[rows, 0])  # the level's weights, no other level's
        assert not np.array_equal(out[rows, 0], w[rows, 0])  # moved among the level's segments
    assert np.array_equal(out, shuffled_within(w, level, np.random.default_rng(0)))  # the seed decides it
    assert np.array_equal(w, before)  # the input is left as it was


def test_rank_agreement_is_within_each_level_not_across():
    level = np.repeat([0, 1], 100)
    reference = np.arange(200.0)
    scores = reference.copy()
    scores[level == 1] = -reference[level == 1]  # level 1 ranked backwards, but far above level 0
    scores[level == 1] += 1000.0

    r = rank_agreement(scores, reference, level)

    assert r["L0"] == 1.0 and r["L1"] == -1.0
    assert r["all"] > 0.5  # across levels the order of the levels dominates


def test_level_start_groups_split_each_level_by_start_bin():
    level = np.array([0, 0, 0, 1, 1, 1])
    start = np.array([0, 31, 32, 0, 160, 200])  # bins 0-31, 32-63, ..., 160+

    assert shuffle_groups("level", level, start) is level
    g = shuffle_groups("level-start", level, start)
    assert g[0] == g[1] and len({g[0], g[2], g[3], g[4]}) == 4 and g[4] == g[5]


def test_mean_by_level_start_is_in_sd_units_per_level_and_start_bin():
    level = np.array([0, 0, 1, 1])
    start = np.array([0, 100, 0, 100])  # bins 0-31 and 96-127
    scores = np.array([-1.0, -1.0, 0.0, 2.0])  # level 1 climbs with the start, level 0 does not

    means = mean_by_level_start(scores, level, start)

    z = (scores - scores.mean()) / scores.std()
    assert means[0][0] == means[0][3] == round(z[0], 2)
    assert means[1][0] == round(z[2], 2) and means[1][3] == round(z[3], 2)
    assert np.isnan(means[0][1])  # no segment starts at 32-63


def test_state_separability_finds_the_steps_where_the_state_tells_the_best_level():
    rng = np.random.default_rng(0)
    k, t = 400, 64
    episode = np.arange(k)
    start = np.where(np.arange(k) % 2 == 0, 0, 128)  # half the segments early, half late
    best = (np.arange(k) // 2) % 4 == 3  # a quarter of the early and of the late segments
    obs = rng.standard_normal((k, t, 3))
    late = start >= 128
    obs[late & best, :, 0] += 5.0  # the best level's states stand apart only late in the episode

    out = state_separability(obs, best, episode, start)

    assert len(out) == len(STEP_BINS) - 1
    early_acc, early_share = out[0]
    late_acc, _ = out[STEP_BINS.index(128)]
    assert early_acc <= early_share + 0.05  # early the state says no more than the majority class
    assert late_acc > 0.98
    assert all(np.isnan(v) for v in out[STEP_BINS.index(64)])  # no segment covers steps 64-95


def test_best_level_weights_are_one_on_the_best_levels_steps_only():
    level = np.array([0, 3, 1, 3, 2])
    w = best_level_weights(level, 4)
    assert w.shape == (5, 4)
    assert (w[[1, 3]] == 1).all() and (w[[0, 2, 4]] == 0).all()


def test_out_must_be_a_new_or_empty_folder(tmp_path):
    import subprocess
    import sys

    (tmp_path / "metrics.jsonl").write_text("{}\n")  # an earlier step's history, which would mix in
    out = subprocess.run([sys.executable, "-m", "experiments.diagnostics", "--dataset", "1", "--checkpoint",
                          "x.pt", "--out", str(tmp_path)], capture_output=True, text=True)
    assert out.returncode == 2
    assert f"--out must be a new or empty folder, {tmp_path} holds files" in out.stderr


def test_the_best_level_and_all_levels_are_one_choice():
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-m", "experiments.diagnostics", "--dataset", "1", "--best-level",
                          "--all-levels"], capture_output=True, text=True)
    assert out.returncode == 2
    assert "--all-levels: not allowed with argument --best-level" in out.stderr
