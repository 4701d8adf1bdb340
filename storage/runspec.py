"""What a training run is asked to do, as both sides see it: the server validates and queues a
`RunSpec`, the trainer resolves it into an algorithm's typed Config. It names the algorithms and
presets, and describes each algorithm's typed Config (`algo_options.json`, written from the
trainer's dataclasses by `trainer.service.train_job.write_options_schema`; a test checks they
agree), so the server can check a request's options without importing the trainer (torch, MuJoCo).
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Optional

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, model_validator

from storage.db import MAX_INTEGER
from storage.errors import InputError

# The names `trainer.algos.ALGOS` implements (a test checks they agree).
ALGO_NAMES = ("paws", "paws-transformer", "paws-state", "paws-state-transformer", "bc", "cpl", "cpl-kl", "piql", "pt", "dppo")
PRESET_NAMES = ("cpu", "paper")


def check_algo(name: str) -> str:
    if name not in ALGO_NAMES:
        raise InputError(f"unknown algorithm {name!r}; known: {', '.join(ALGO_NAMES)}")
    return name


def check_preset(name: str) -> str:
    if name not in PRESET_NAMES:
        raise InputError(f"unknown preset {name!r}; known: {', '.join(PRESET_NAMES)}")
    return name


OPTIONS_FILE = Path(__file__).with_name("algo_options.json")
# algo -> its Config's fields; a field is {"fields": {...}} (a nested config), {"choices": [...]}
# or {"type": "int" | "float" | "bool" | "str" | "any"}, with "nullable": true where None is allowed.
OPTIONS: dict[str, dict[str, Any]] = json.loads(OPTIONS_FILE.read_text())


@dataclass(frozen=True)
class Bound:
    """The values a numeric option may take: at least (or, `open_low`, above) `low`, at most (or,
    `open_high`, below) `high`; None: no bound on that side."""

    low: Optional[float] = None
    high: Optional[float] = None
    open_low: bool = False
    open_high: bool = False

    def holds(self, v: float) -> bool:
        return ((self.low is None or (v > self.low if self.open_low else v >= self.low))
                and (self.high is None or (v < self.high if self.open_high else v <= self.high)))

    def __str__(self) -> str:
        if self.high is None:
            return f"{'>' if self.open_low else '>='} {self.low:g}"
        if self.low is None:
            return f"{'<' if self.open_high else '<='} {self.high:g}"
        return f"in {'(' if self.open_low else '['}{self.low:g}, {self.high:g}{')' if self.open_high else ']'}"


COUNT = Bound(1)  # steps, sizes, batch sizes, intervals: at least one
NONNEGATIVE = Bound(0)
POSITIVE = Bound(0, open_low=True)  # learning rates, temperatures, scales
FRACTION = Bound(0, 1)
SHARE = Bound(0, 1, open_high=True)  # dropout, held-out fraction: 1 would leave nothing
RATE = Bound(0, 1, open_low=True)  # a target reached or a step taken: 0 would never get there

# What each numeric option of the configs means, as a range: one entry a name (a dotted path for
# the nested configs), the same meaning in every algorithm that has it. `check_options` refuses a
# value outside it, so a run that could only fail in the worker is refused when it is queued. A
# numeric option with no range of its own (the log-std limits) is in UNBOUNDED; a test checks
# that every numeric option of `algo_options.json` is in one of the two.
BOUNDS: dict[str, Bound] = {
    "seed": Bound(0, 2**31 - 1), "steps": COUNT,
    "data.dataset_id": NONNEGATIVE, "data.batch_id": COUNT, "data.max_pairs": COUNT,
    "data.min_gold_accuracy": FRACTION, "data.val_fraction": SHARE,
    "eval.every": COUNT, "eval.episodes": COUNT, "eval.horizon": COUNT, "eval.window": COUNT,
    "policy.hidden": COUNT, "policy.depth": COUNT, "policy.dropout": SHARE, "policy.lr": POSITIVE,
    "policy.batch_segments": COUNT, "policy.fixed_std": POSITIVE,
    "runtime.threads": COUNT,
    # PAWS: the advantage model, Eq. 3's stop and Eq. 9's target
    "mlp_hidden": COUNT, "mlp_layers": COUNT, "transformer_width": COUNT, "transformer_layers": COUNT,
    "transformer_heads": COUNT, "transformer_dropout": SHARE, "max_len": COUNT, "adv_lr": POSITIVE,
    "adv_batch": COUNT, "adv_max_steps": COUNT, "adv_min_steps": NONNEGATIVE, "adv_check_every": COUNT,
    "stop_accuracy": RATE, "target_neff": RATE, "gamma": FRACTION,
    # CPL and CPL (KL)
    "alpha": POSITIVE, "bias": FRACTION, "bc_steps": NONNEGATIVE, "pair_batch": COUNT,
    "warmup_steps": NONNEGATIVE, "cpl_lr_scale": POSITIVE,
    # PIQL and PT: the reward model and IQL
    "hidden": COUNT, "lr": POSITIVE, "reward_steps": COUNT, "reward_patience": COUNT, "reward_batch": COUNT,
    "reward_check_every": COUNT, "reward_lr": POSITIVE, "critic_steps": COUNT, "critic_batch": COUNT,
    "expectile": Bound(0, 1, open_low=True, open_high=True), "temperature": POSITIVE, "max_weight": POSITIVE,
    "polyak": RATE, "width": COUNT, "layers": COUNT, "heads": COUNT, "attn_dim": COUNT, "dropout": SHARE,
    # DPPO
    "lambd": NONNEGATIVE, "dist_temperature": POSITIVE,
}
UNBOUNDED = frozenset({"policy.log_std_min", "policy.log_std_max"})

# What a string option may spell, where not every string is a value (`trainer.learn.policy.setup`
# takes these devices).
DEVICE = re.compile(r"auto|cpu|cuda(:[0-9]+)?")
PATTERNS: dict[str, tuple[re.Pattern[str], str]] = {"runtime.device": (DEVICE, "auto, cpu, cuda or cuda:N")}


def check_options(algo: str, options: dict[str, Any]) -> None:
    """Raise ValueError naming the first option the algorithm's typed Config would not take: an
    unknown key, a value of the wrong type, a non-finite number, an integer out of range, or a
    value outside the option's range (`BOUNDS`)."""
    _check_fields(OPTIONS[check_algo(algo)], options, "")


def _check_fields(fields: dict[str, Any], options: Any, prefix: str) -> None:
    if not isinstance(options, dict):
        raise InputError(f"option {prefix.rstrip('.')!r} must be a mapping, got {options!r}")
    for key, value in options.items():
        name = prefix + str(key)
        kind = fields.get(key)
        if kind is None:
            raise InputError(f"unknown option {name!r}; known: {', '.join(fields)}")
        if "fields" in kind:
            _check_fields(kind["fields"], value, name + ".")
        elif value is None:
            if not kind.get("nullable"):
                raise InputError(f"option {name!r} must not be null")
        elif "choices" in kind:
            if value not in kind["choices"]:
                raise InputError(f"option {name!r} must be one of {', '.join(map(str, kind['choices']))}, "
                                 f"got {value!r}")
        else:
            _check_value(kind["type"], value, name)
            bound = BOUNDS.get(name)
            if bound is not None and kind["type"] in ("int", "float") and not bound.holds(value):
                raise InputError(f"option {name!r} must be {bound}, got {value!r}")
            pattern = PATTERNS.get(name)
            if pattern is not None and not pattern[0].fullmatch(value):
                raise InputError(f"option {name!r} takes {pattern[1]}, got {value!r}")


def _fits(kind: str, value: Any) -> bool:
    if kind == "bool":
        return isinstance(value, bool)
    if kind == "str":
        return isinstance(value, str)
    if kind not in ("int", "float") or isinstance(value, bool):
        return kind == "any"
    if isinstance(value, int):
        return abs(value) <= MAX_INTEGER
    return kind == "float" and isinstance(value, float) and math.isfinite(value)


_EXPECTED = {"bool": "true or false", "str": "a string", "int": "an integer of at most 64 bits",
             "float": "a finite number"}


def _check_value(kind: str, value: Any, name: str) -> None:
    if not _fits(kind, value):
        raise InputError(f"option {name!r} must be {_EXPECTED[kind]}, got {value!r}")


AlgoName = Annotated[str, AfterValidator(check_algo)]
PresetName = Annotated[str, AfterValidator(check_preset)]


class RunData(BaseModel):
    """Which offline data and which labels a run learns from."""

    model_config = ConfigDict(extra="forbid")

    dataset_id: int = Field(ge=1, le=MAX_INTEGER)
    batch_id: Optional[int] = Field(None, ge=1, le=MAX_INTEGER, description="Only this batch's labels.")
    batch_ids: Optional[list[Annotated[int, Field(ge=1, le=MAX_INTEGER)]]] = Field(
        None, min_length=1, max_length=1000, description="Only these batches' labels (e.g. the rounds "
                                                         "of an active selection).")
    labeller: Optional[str] = Field(None, min_length=1, max_length=100,
                                    description="Only this annotator's or teacher's labels.")
    labeller_kind: Optional[str] = Field(None, description="Only labels of this kind (human).")
    min_gold_accuracy: Optional[float] = Field(
        None, ge=0, le=1, description="Only labels of labellers whose accuracy on the selected labels' gold "
                                      "pairs is at least this; labellers without gold answers are dropped.")


    @model_validator(mode="after")
    def _one_way_to_name_batches(self) -> RunData:
        if self.batch_id is not None and self.batch_ids is not None:
            raise ValueError("give batch_id (one batch) or batch_ids (several), not both")
        return self


class RunSpec(BaseModel):
    """A run as stored on its Run row (before the algorithm's defaults are resolved)."""

    model_config = ConfigDict(extra="forbid")

    algo: AlgoName = "paws"
    preset: PresetName = "cpu"
    seed: int = Field(0, ge=0, le=2**31 - 1)
    data: RunData
    options: dict[str, Any] = Field(default_factory=dict)

    @model_validator(mode="after")
    def _options_fit_the_config(self) -> RunSpec:
        check_options(self.algo, self.options)
        return self

    @classmethod
    def make(cls, *, dataset_id: int, algo: str, seed: int, preset: str = "cpu",
             batch_id: Optional[int] = None, labeller: Optional[str] = None, human: bool = False,
             options: Optional[dict[str, Any]] = None,
             batch_ids: Optional[list[int]] = None, min_gold_accuracy: Optional[float] = None) -> RunSpec:
        data = RunData(dataset_id=dataset_id, batch_id=batch_id, batch_ids=batch_ids,
                       labeller=labeller, labeller_kind="human" if human else None,
                       min_gold_accuracy=min_gold_accuracy)
        return cls(algo=algo, preset=preset, seed=seed, data=data, options=options or {})

    def to_json(self) -> dict[str, Any]:
        """The JSON-able form stored on the run (unset data fields left out)."""
        return self.model_dump(exclude_none=True)
