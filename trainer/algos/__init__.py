"""Offline preference-learning algorithms, one file each (docs/training.md).

`ALGOS` maps an algorithm name to its module; each module has a `Config` dataclass and
`train(cfg, tracker=None) -> Result`.
"""

from __future__ import annotations

import importlib
from types import ModuleType

from storage.runspec import ALGO_NAMES

# name -> (module, fixed config overrides). The state-level ablation and the transformer variant
# are options of paws.py, named here so runs and benchmarks can refer to them; with both, the
# four are the cells of the paper's Table 3 (segment or state weights, MLP or transformer).
ALGOS: dict[str, tuple[str, dict]] = {
    "paws": ("trainer.algos.paws", {}),
    "paws-transformer": ("trainer.algos.paws", {"advantage_model": "transformer"}),
    "paws-state": ("trainer.algos.paws", {"weighting": "state"}),
    "paws-state-transformer": ("trainer.algos.paws", {"weighting": "state", "advantage_model": "transformer"}),
    "bc": ("trainer.algos.bc", {}),
    "cpl": ("trainer.algos.cpl", {}),
    "cpl-kl": ("trainer.algos.cpl_kl", {}),
    "piql": ("trainer.algos.piql", {}),
    "pt": ("trainer.algos.pt", {}),
    "dppo": ("trainer.algos.dppo", {}),
}


assert tuple(ALGOS) == ALGO_NAMES, "storage.runspec.ALGO_NAMES must name exactly these algorithms"


def algo_module(name: str) -> tuple[ModuleType, dict]:
    if name not in ALGOS:
        raise ValueError(f"unknown algorithm {name!r}; known: {', '.join(ALGOS)}")
    mod, fixed = ALGOS[name]
    return importlib.import_module(mod), dict(fixed)
