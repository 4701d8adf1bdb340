from pathlib import Path

import numpy as np
import pytest

from storage import db
from storage.datasets import get_dataset, segment_arrays
from trainer.behaviour.policies import SACPolicy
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


def test_advantage_teacher_on_a_scripted_expert_labels_as_the_expert(dataset):
    """With a fixed sigma the expert's expected log-likelihood is the same in every state: the
    centred score is the plain one plus a constant, and every decision is the same."""
    with db.session() as s:
        row = get_dataset(s, dataset)
    segs = segment_arrays(row, ("obs", "obs_full", "action", "reward"))
    plain = segment_scores(TeacherConfig("expert"), row.task, segs)
    centred = segment_scores(TeacherConfig("advantage"), row.task, segs)
    d, t = segs["action"].shape[-1], segs["action"].shape[-2]
    np.testing.assert_allclose(centred - plain, t * (0.5 * d + d * np.log(0.3) + 0.5 * d * np.log(2 * np.pi)))
    assert TeacherConfig("advantage").labeller_name() == "oracle:advantage:sigma=0.3"


SAC_EXPERT = str(Path(__file__).resolve().parents[3] / "trainer/behaviour/checkpoints/door-open-v3/actor_000067500.pt")


def test_sac_advantage_is_centred_at_each_state_and_a_function_of_the_state():
    policy = SACPolicy(SAC_EXPERT, rng=np.random.default_rng(1))
    rng = np.random.default_rng(0)
    obs = rng.normal(0, 0.3, (6, policy.actor.obs_dim)).astype(np.float32)
    base = policy.expected_log_prob(obs)
    # the estimate at a state does not depend on what else is scored with it
    np.testing.assert_allclose(policy.expected_log_prob(obs[::-1])[::-1], base, rtol=1e-12)
    np.testing.assert_allclose(policy.expected_log_prob(obs[:2]), base[:2], rtol=1e-12)
    # the expert's own actions score about 0 on average at each state: E log pi - E log pi
    draws = np.stack([policy.log_prob(obs, np.stack([policy.act(None, o) for o in obs])) for _ in range(400)])
    centred = draws.mean(0) - base
    spread = draws.std(0) / np.sqrt(400)
    assert np.all(np.abs(centred) < 4 * spread + 0.35), (centred, spread)
    # and states differ: the plain log-likelihood carries each state's own entropy
    assert np.ptp(base) > 5
    # two equal segments of SAC actions tie under the advantage teacher
    segs = {"obs": np.repeat(obs[None, :4], 2, 0), "action": np.repeat(np.tanh(rng.normal(0, 0.5, (1, 4, 4))), 2, 0)}
    cfg = TeacherConfig("advantage", checkpoint=SAC_EXPERT)
    s1, s2 = segment_scores(cfg, "door-open-v3", segs)
    assert decide(np.array([s1]), np.array([s2]), cfg, np.random.default_rng(0)) == ["equal"]
