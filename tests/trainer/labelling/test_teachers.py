import numpy as np
import pytest

from storage import db
from storage.datasets import get_dataset, segment_arrays
from trainer.labelling.teachers import TeacherConfig, decide, gaussian_log_likelihood, segment_scores, summed_reward


def test_gaussian_log_likelihood_by_hand():
    # one segment, two steps, 1-d action, sigma 1: log N(0;0,1) + log N(1;0,1)
    a = np.array([[[0.0], [1.0]]])
    star = np.zeros_like(a)
    expected = 2 * (-0.5 * np.log(2 * np.pi)) - 0.5
    np.testing.assert_allclose(gaussian_log_likelihood(a, star, 1.0), [expected])
    # sigma 0.5 on 2-d actions, one step, error (0.5, 0): -0.5*0.25/0.25 - 2 log 0.5 - log 2 pi
    a = np.array([[[0.5, 0.0]]])
    np.testing.assert_allclose(gaussian_log_likelihood(a, np.zeros_like(a), 0.5),
                               [-0.5 - 2 * np.log(0.5) - np.log(2 * np.pi)])


def test_summed_reward():
    np.testing.assert_allclose(summed_reward(np.array([[1.0, 2.0, 3.0], [0.0, 0.0, -1.0]])), [6.0, -1.0])


def test_decide_deterministic_equal_and_mistakes():
    rng = np.random.default_rng(0)
    s1, s2 = np.array([0.0, 5.0, 1.0, 2.0]), np.array([1.0, 4.0, 1.0, 2.05])
    assert decide(s1, s2, TeacherConfig("return"), rng) == ["right", "left", "equal", "right"]
    assert decide(s1, s2, TeacherConfig("return", equal_threshold=0.1), rng) == [
        "right", "left", "equal", "equal"]
    assert decide(s1, s2, TeacherConfig("return", mistake_rate=1.0), rng) == [
        "left", "right", "equal", "left"]


def test_boltzmann_teacher():
    rng = np.random.default_rng(0)
    s1, s2 = np.zeros(4000), np.full(4000, 1.0)
    near = decide(s1, s2, TeacherConfig("return", beta=1e3), rng)
    assert near.count("right") == 4000
    soft = decide(s1, s2, TeacherConfig("return", beta=1.0), rng)
    frac = soft.count("right") / 4000  # sigmoid(1) = 0.731
    assert abs(frac - 1 / (1 + np.exp(-1))) < 0.03


def test_teacher_config_errors_and_names():
    with pytest.raises(ValueError, match="unknown teacher 'human'"):
        TeacherConfig("human")
    with pytest.raises(ValueError, match="mistake rate"):
        TeacherConfig("expert", mistake_rate=1.5)
    assert TeacherConfig("expert").labeller_name() == "oracle:expert:sigma=0.3"
    assert TeacherConfig("return", beta=2, mistake_rate=0.1).labeller_name() == \
        "oracle:return:beta=2:mistake=0.1"


def test_expert_teacher_prefers_better_behaviour(dataset):
    with db.session() as s:
        row = get_dataset(s, dataset)
    segs = segment_arrays(row, ("obs", "obs_full", "action", "reward"))
    scores = segment_scores(TeacherConfig("expert"), row.task, segs)
    worst, best = scores[segs["level"] == 0], scores[segs["level"] == 3]
    assert len(worst) and len(best)
    # the expert's own (p=0) actions score highest; mostly-random actions score far lower
    assert np.median(best) > np.median(worst) + 50


def test_exact_ties_are_equal_whatever_the_noise():
    # 72.0 vs 72.0 + 1e-11 is float round-off (relative 1e-13): a tie; 72 vs 72.5 is not.
    s1, s2 = np.array([72.0, 72.0, -3.0]), np.array([72.0 + 1e-11, 72.5, -3.0])
    rng = np.random.default_rng(0)
    assert decide(s1, s2, TeacherConfig("expert"), rng) == ["equal", "right", "equal"]
    # a Boltzmann teacher and a teacher that always errs still call exact ties equal
    assert decide(s1, s2, TeacherConfig("expert", beta=1.0, mistake_rate=1.0), rng)[::2] == ["equal", "equal"]
    # tie_rtol 0 gives back the old behaviour: only bit-identical scores are equal
    assert decide(s1, s2, TeacherConfig("expert", tie_rtol=0.0), rng) == ["right", "right", "equal"]
    with pytest.raises(ValueError, match="tie tolerance"):
        TeacherConfig("expert", tie_rtol=-1e-3)


def test_two_segments_of_the_expert_s_own_actions_tie(dataset):
    """Segments of the undegraded expert (level 3) score the same up to round-off (about 1e-11 apart
    after the float32 store): the expert teacher calls them equal, where a zero tolerance would
    have let the round-off decide."""
    with db.session() as s:
        row = get_dataset(s, dataset)
    segs = segment_arrays(row, ("obs", "obs_full", "action", "reward"))
    scores = segment_scores(TeacherConfig("expert"), row.task, segs)
    best = np.sort(scores[segs["level"] == 3])[-2:]
    assert best[1] != best[0] and best[1] - best[0] < 1e-6 * abs(best[1])
    rng = np.random.default_rng(0)
    assert decide(best[:1], best[1:], TeacherConfig("expert"), rng) == ["equal"]
    assert decide(best[:1], best[1:], TeacherConfig("expert", tie_rtol=0.0), rng) == ["right"]
