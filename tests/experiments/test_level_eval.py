"""`experiments.level_eval`: each shipped level's actor through the policies' Evaluator, greedy and
sampled, beside its manifest; the same numbers on a second call; a task without levels refused."""

import json

import pytest

from experiments.level_eval import evaluate_levels
from trainer.behaviour.levels import MANIFEST, SHIPPED_DIR

pytestmark = pytest.mark.sim


def test_every_level_is_evaluated_greedy_and_sampled_beside_its_manifest():
    rows = evaluate_levels("Hopper-v5", episodes=2, seed=0, horizon=20)

    manifest = json.loads((SHIPPED_DIR / "Hopper-v5" / MANIFEST).read_text())
    assert [(r.level, r.step) for r in rows] == [(lv["level"], lv["step"]) for lv in manifest["levels"]]
    assert [r.manifest_return for r in rows] == [lv["mean_return"] for lv in manifest["levels"]]
    for r in rows:
        assert set(r.deterministic) == set(r.sampled) == {"eval/return", "eval/success_rate"}
    greedy = [r.deterministic["eval/return"] for r in rows]
    assert len(set(greedy)) == len(greedy)  # four different actors act differently
    again = evaluate_levels("Hopper-v5", episodes=2, seed=0, horizon=20)
    assert [r.deterministic for r in again] == [r.deterministic for r in rows]  # the same episodes
    assert [r.sampled for r in again] == [r.sampled for r in rows]  # the seed decides the samples


def test_a_task_without_shipped_levels_is_refused():
    with pytest.raises(ValueError, match="no shipped levels for 'reach-v3'"):
        evaluate_levels("reach-v3", episodes=1)
