"""Every numeric run option has a range (`storage.runspec.BOUNDS`), the configs' defaults and
presets lie inside it, and a value outside it is refused before a run is queued."""

from __future__ import annotations

import json
from collections.abc import Iterator
from typing import Any

import pytest

from storage.runspec import BOUNDS, OPTIONS_FILE, UNBOUNDED, Bound, RunSpec, check_options
from trainer.algos import algo_module
from trainer.learn.config import build, merge, to_dict


def _numeric(fields: dict[str, Any], prefix: str = "") -> Iterator[str]:
    for key, kind in fields.items():
        if "fields" in kind:
            yield from _numeric(kind["fields"], f"{prefix}{key}.")
        elif kind.get("type") in ("int", "float"):
            yield prefix + key


def test_every_numeric_option_has_a_range_and_every_range_an_option():
    stored = json.loads(OPTIONS_FILE.read_text())
    numeric = {name for fields in stored.values() for name in _numeric(fields)}
    assert sorted(numeric - set(BOUNDS) - UNBOUNDED) == []  # a new option: give it its range
    assert sorted((set(BOUNDS) | UNBOUNDED) - numeric) == []  # a range of an option that is gone


@pytest.mark.sim  # the algorithms' modules import torch
@pytest.mark.parametrize("algo", json.loads(OPTIONS_FILE.read_text()))
def test_the_defaults_and_presets_lie_inside_the_ranges(algo):
    mod, fixed = algo_module(algo)
    for over in mod.PRESETS.values():
        check_options(algo, to_dict(build(mod.Config, merge(fixed, over))))


@pytest.mark.parametrize("algo, options, message", [
    ("paws", {"eval": {"every": 0}}, "option 'eval.every' must be >= 1, got 0"),
    ("bc", {"eval": {"every": -1}}, "option 'eval.every' must be >= 1, got -1"),
    ("cpl", {"policy": {"lr": -1}}, "option 'policy.lr' must be > 0, got -1"),
    ("paws", {"policy": {"lr": 0.0}}, "option 'policy.lr' must be > 0, got 0.0"),
    ("paws", {"policy": {"dropout": 1.0}}, "option 'policy.dropout' must be in [0, 1), got 1.0"),
    ("paws", {"data": {"val_fraction": -0.1}}, "option 'data.val_fraction' must be in [0, 1), got -0.1"),
    ("paws", {"target_neff": 0}, "option 'target_neff' must be in (0, 1], got 0"),
    ("paws", {"gamma": 1.5}, "option 'gamma' must be in [0, 1], got 1.5"),
    ("piql", {"expectile": 1}, "option 'expectile' must be in (0, 1), got 1"),
    ("cpl", {"bc_steps": -5}, "option 'bc_steps' must be >= 0, got -5"),
    ("bc", {"steps": 0}, "option 'steps' must be >= 1, got 0"),
    ("bc", {"runtime": {"threads": 0}}, "option 'runtime.threads' must be >= 1, got 0"),
])
def test_a_value_outside_its_range_is_refused_with_its_range(algo, options, message):
    with pytest.raises(ValueError) as e:
        check_options(algo, options)
    assert str(e.value) == message
    with pytest.raises(ValueError, match="must be"):
        RunSpec.make(dataset_id=1, algo=algo, seed=0, options=options)


@pytest.mark.parametrize("algo, options", [
    ("paws", {"eval": {"every": 1}, "policy": {"lr": 1e-9, "dropout": 0.0, "fixed_std": None}}),
    ("cpl", {"bc_steps": 0, "warmup_steps": None, "bias": 1.0}),
    ("paws", {"target_neff": 1, "stop_accuracy": 1.0, "data": {"val_fraction": 0}}),
    ("paws", {"policy": {"log_std_min": -20.0, "log_std_max": 10.0}}),
])
def test_values_at_the_edges_of_their_ranges_are_taken(algo, options):
    check_options(algo, options)


@pytest.mark.parametrize("device, taken", [("auto", True), ("cpu", True), ("cuda", True), ("cuda:1", True),
                                            ("tpu", False), ("cuda:", False), ("CPU", False), ("", False)])
def test_a_device_is_one_the_trainer_can_use(device, taken):
    options = {"runtime": {"device": device}}
    if taken:
        check_options("paws", options)
        return
    with pytest.raises(ValueError) as e:
        RunSpec.make(dataset_id=1, algo="paws", seed=0, options=options)
    assert f"option 'runtime.device' takes auto, cpu, cuda or cuda:N, got {device!r}" in str(e.value)


def test_a_bound_says_its_range():
    assert [str(b) for b in (Bound(1), Bound(0, open_low=True), Bound(0, 1), Bound(0, 1, open_high=True),
                             Bound(high=3))] == [">= 1", "> 0", "in [0, 1]", "in [0, 1)", "<= 3"]
    assert Bound(0, 1, open_low=True).holds(1) and not Bound(0, 1, open_low=True).holds(0)
