"""`build` turns plain option dicts into typed configs and rejects bad options before a run starts."""

from __future__ import annotations

import re

import pytest

from trainer.algos import paws
from trainer.learn.config import build, merge, to_dict
from trainer.learn.data import DataConfig
from trainer.learn.evaluation import EvalConfig
from trainer.learn.policy import PolicyConfig


def test_defaults_and_nested_options():
    cfg = build(paws.Config, {"steps": 10, "eval": {"every": 5}, "policy": {"hidden": 32}})
    assert cfg.steps == 10 and cfg.eval.every == 5 and cfg.policy.hidden == 32
    # everything not given keeps its default, nested ones included
    assert cfg.eval.episodes == EvalConfig().episodes and cfg.policy.depth == PolicyConfig().depth
    assert cfg.weighting == "segment"
    assert build(paws.Config) == paws.Config() == build(paws.Config, {})


def test_unknown_option_is_named_with_the_known_ones():
    with pytest.raises(ValueError) as e:
        build(paws.Config, {"stepz": 10, "bogus": 1, "steps": 3})
    msg = str(e.value)
    assert "trainer.algos.paws.Config" in msg
    assert "unknown option(s) bogus, stepz;" in msg  # sorted, and only the unknown ones
    known = msg.split("known: ", 1)[1].split(", ")
    assert known[:2] == ["data", "policy"] and "steps" in known and "weighting" in known
    assert "stepz" not in known


def test_unknown_nested_option_names_the_nested_config():
    with pytest.raises(ValueError, match=r"PolicyConfig: unknown option\(s\) hiden; known: hidden, depth"):
        build(paws.Config, {"policy": {"hiden": 32}})


@pytest.mark.parametrize("options, message", [
    ({"steps": True}, "option 'steps' must be an integer, got True"),  # bool is an int in Python, not here
    ({"steps": 2.5}, "option 'steps' must be an integer, got 2.5"),
    ({"steps": "10"}, "option 'steps' must be an integer, got '10'"),
    ({"gamma": "0.9"}, "option 'gamma' must be a number, got '0.9'"),
    ({"gamma": False}, "option 'gamma' must be a number, got False"),
    ({"standardise": 1}, "option 'standardise' must be true or false, got 1"),
    ({"policy": 3}, "option 'policy' must be a mapping, got 3"),
    ({"eval": [1, 2]}, "option 'eval' must be a mapping, got [1, 2]"),
    ({"advantage_model": "cnn"}, "option 'advantage_model' must be one of mlp, transformer, got 'cnn'"),
    ({"weighting": "step"}, "option 'weighting' must be one of segment, state, got 'step'"),
    ({"data": {"batch_id": True}}, "option 'batch_id' must be an integer, got True"),  # Optional[int]
    ({"data": {"labeller": 5}}, "option 'labeller' must be a string, got 5"),  # Optional[str]
    ({"policy": {"fixed_std": "0.7"}}, "option 'fixed_std' must be a number, got '0.7'"),  # Optional[float]
])
def test_wrong_types_are_rejected(options, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        build(paws.Config, options)


def test_optional_fields_accept_none():
    cfg = build(paws.Config, {"data": {"batch_id": None, "labeller": None, "max_pairs": None},
                              "policy": {"fixed_std": None}})
    assert cfg.data.batch_id is None and cfg.data.labeller is None and cfg.data.max_pairs is None
    assert cfg.policy.fixed_std is None  # the learned-std policy
    # and their value type when not None
    cfg = build(DataConfig, {"batch_id": 4, "labeller": "alice"})
    assert cfg.batch_id == 4 and cfg.labeller == "alice"


def test_none_is_rejected_where_the_field_is_not_optional():
    with pytest.raises(ValueError, match="option 'steps' must be an integer, got None"):
        build(paws.Config, {"steps": None})


def test_ints_are_accepted_for_float_fields_and_become_floats():
    cfg = build(paws.Config, {"gamma": 1, "target_neff": 0, "policy": {"lr": 1, "fixed_std": 2}})
    assert cfg.gamma == 1.0 and type(cfg.gamma) is float
    assert type(cfg.target_neff) is float
    assert cfg.policy.lr == 1.0 and type(cfg.policy.lr) is float
    assert cfg.policy.fixed_std == 2.0 and type(cfg.policy.fixed_std) is float  # Optional[float] too


def test_a_nested_config_instance_is_taken_as_is():
    pol = PolicyConfig(hidden=7)
    cfg = build(paws.Config, {"policy": pol})
    assert cfg.policy is pol


def test_merge_is_nested_and_leaves_its_inputs_alone():
    base = {"steps": 10, "policy": {"hidden": 32, "batch_segments": 4}, "eval": {"every": 10}}
    over = {"policy": {"hidden": 64}, "eval": 5, "seed": 3}
    out = merge(base, over)
    # policy merges key by key; a non-dict replaces a dict; new keys are added
    assert out == {"steps": 10, "policy": {"hidden": 64, "batch_segments": 4}, "eval": 5, "seed": 3}
    assert base == {"steps": 10, "policy": {"hidden": 32, "batch_segments": 4}, "eval": {"every": 10}}
    assert over == {"policy": {"hidden": 64}, "eval": 5, "seed": 3}
    # a dict replaces a non-dict
    assert merge({"a": 1}, {"a": {"b": 2}}) == {"a": {"b": 2}}
    # three levels deep
    assert merge({"a": {"b": {"c": 1, "d": 2}}}, {"a": {"b": {"d": 3}}}) == {"a": {"b": {"c": 1, "d": 3}}}


def test_merged_options_build():
    preset = {"steps": 50000, "policy": {"batch_segments": 64}, "runtime": {"bf16": False}}
    cfg = build(paws.Config, merge(preset, {"policy": {"hidden": 16}, "weighting": "state"}))
    # the preset's nested batch_segments survives the override of its sibling hidden
    assert cfg.policy.batch_segments == 64 and cfg.policy.hidden == 16
    assert cfg.runtime.bf16 is False and cfg.steps == 50000 and cfg.weighting == "state"


def test_to_dict_round_trips():
    cfg = build(paws.Config, {"steps": 7, "policy": {"fixed_std": None}, "data": {"labeller": "bob"}})
    assert build(paws.Config, to_dict(cfg)) == cfg


def test_nested_options_refine_the_field_s_own_default():
    """CPL's policy default has lr 1e-4; setting only its width must keep that learning rate."""
    from trainer.algos import cpl

    cfg = build(cpl.Config, {"policy": {"hidden": 64}})
    assert cfg.policy.hidden == 64 and cfg.policy.lr == 1e-4
    assert build(cpl.Config, {"policy": {"lr": 3e-4}}).policy.lr == 3e-4
