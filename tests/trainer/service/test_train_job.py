"""The run options the server checks without the trainer agree with the algorithms' typed configs."""

from __future__ import annotations

import json

import pytest

from storage.runspec import OPTIONS_FILE, RunSpec, check_options
from trainer.algos import algo_module
from trainer.learn.config import build, merge
from trainer.service.train_job import options_schema


def test_the_stored_options_schema_is_the_configs_own():
    """storage/algo_options.json is what the configs say today; if this fails, run
    `python -c "from trainer.service.train_job import write_options_schema as w; w()"`."""
    assert json.loads(OPTIONS_FILE.read_text()) == options_schema()


@pytest.mark.parametrize("algo, options", [
    ("paws", {"steps": 5, "eval": {"every": 5}, "policy": {"lr": 1e-3, "fixed_std": None}}),
    ("paws-transformer", {"transformer_width": 32, "stop_on": "train"}),
    ("cpl", {"bc_steps": None, "warmup_steps": 3, "alpha": 1}),
    ("piql", {"runtime": {"device": "cpu", "threads": 1}}),
    ("bc", {"nope": 1}),
    ("bc", {"policy": {"hidden": "wide"}}),
    ("paws", {"advantage_model": "rnn"}),
    ("paws", {"standardise": "yes"}),
    ("cpl", {"policy": 3}),
    ("paws", {"steps": None}),
])
def test_check_options_agrees_with_building_the_config(algo, options):
    mod, fixed = algo_module(algo)
    try:
        build(mod.Config, merge(fixed, options))
    except ValueError:
        built = False
    else:
        built = True
    try:
        check_options(algo, options)
    except ValueError:
        checked = False
    else:
        checked = True
    assert checked == built
    if not checked:
        with pytest.raises(ValueError):
            RunSpec.make(dataset_id=1, algo=algo, seed=0, options=options)
