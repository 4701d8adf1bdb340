"""What a training run is asked to do, as both sides see it: the server validates and queues a
`RunSpec`, the trainer resolves it into an algorithm's typed Config. It names the algorithms and
presets so the server can check a request without importing the trainer (torch, MuJoCo).
"""

from __future__ import annotations

from typing import Annotated, Any, Optional

from pydantic import AfterValidator, BaseModel, ConfigDict, Field

from storage.db import MAX_INTEGER

# The names `trainer.algos.ALGOS` implements (a test checks they agree).
ALGO_NAMES = ("paws", "paws-transformer", "paws-state", "bc", "cpl", "piql")
PRESET_NAMES = ("cpu", "paper")


def check_algo(name: str) -> str:
    if name not in ALGO_NAMES:
        raise ValueError(f"unknown algorithm {name!r}; known: {', '.join(ALGO_NAMES)}")
    return name


def check_preset(name: str) -> str:
    if name not in PRESET_NAMES:
        raise ValueError(f"unknown preset {name!r}; known: {', '.join(PRESET_NAMES)}")
    return name


AlgoName = Annotated[str, AfterValidator(check_algo)]
PresetName = Annotated[str, AfterValidator(check_preset)]


class RunData(BaseModel):
    """Which offline data and which labels a run learns from."""

    model_config = ConfigDict(extra="forbid")

    dataset_id: int = Field(ge=1, le=MAX_INTEGER)
    batch_id: Optional[int] = Field(None, ge=1, le=MAX_INTEGER, description="Only this batch's labels.")
    labeller: Optional[str] = Field(None, min_length=1, max_length=100,
                                    description="Only this annotator's or teacher's labels.")
    labeller_kind: Optional[str] = Field(None, description="Only labels of this kind (human).")


class RunSpec(BaseModel):
    """A run as stored on its Run row (before the algorithm's defaults are resolved)."""

    model_config = ConfigDict(extra="forbid")

    algo: AlgoName = "paws"
    preset: PresetName = "cpu"
    seed: int = Field(0, ge=0, le=2**31 - 1)
    data: RunData
    options: dict[str, Any] = Field(default_factory=dict)

    @classmethod
    def make(cls, *, dataset_id: int, algo: str, seed: int, preset: str = "cpu",
             batch_id: Optional[int] = None, labeller: Optional[str] = None, human: bool = False,
             options: Optional[dict[str, Any]] = None) -> RunSpec:
        data = RunData(dataset_id=dataset_id, batch_id=batch_id, labeller=labeller,
                       labeller_kind="human" if human else None)
        return cls(algo=algo, preset=preset, seed=seed, data=data, options=options or {})

    def to_json(self) -> dict[str, Any]:
        """The JSON-able form stored on the run (unset data fields left out)."""
        return self.model_dump(exclude_none=True)
