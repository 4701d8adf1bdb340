"""The options the commands share, each with one set of bounds; a command gives its own help text
and default. Integers are bounded where the store (`storage.db.MAX_INTEGER`), numpy or the thing
they count limit them, so no value reaches the store or numpy that they cannot hold.

    seed: Annotated[int, opt.seed("Seed for pair sampling.")] = 0
"""

from __future__ import annotations

from typing import Any

import typer

from storage.batchspec import MAX_PAIRS
from storage.db import MAX_INTEGER

SEED_MAX = 2**31 - 1  # a run's seed (storage.runspec.RunSpec), torch's and gymnasium's seeds
COUNT_MAX = 10**9  # episodes, segments, steps of an episode: far past any machine's memory
PROCESSES_MAX = 1024
PRESETS = "cpu (minutes here) or paper (Table 10 sizes)"


def id_option(help: str = "Id.", **kw: Any) -> Any:
    return typer.Option(help=help, min=1, max=MAX_INTEGER, **kw)


def id_argument(help: str = "Id.") -> Any:
    return typer.Argument(help=help, min=1, max=MAX_INTEGER)


def dataset(help: str = "Dataset id.") -> Any:
    return id_option(help)


def seed(help: str = "Seed.") -> Any:
    return typer.Option(help=help, min=0, max=SEED_MAX)


def steps(help: str = "Policy gradient steps.") -> Any:
    return typer.Option(help=help, min=1, max=MAX_INTEGER)


def pairs(help: str = "Number of comparisons.") -> Any:
    return typer.Option(help=help, min=1, max=MAX_PAIRS)


def count(help: str, low: int = 1) -> Any:
    """Episodes, segments, steps: an integer from `low` up."""
    return typer.Option(help=help, min=low, max=COUNT_MAX)


def episodes_per_level(help: str = "Rollouts per behaviour level.") -> Any:
    return count(help)


def segments(help: str = "Number of segments K to sample.") -> Any:
    return count(help)


def processes(help: str) -> Any:
    return typer.Option(help=help, min=1, max=PROCESSES_MAX)


def threads(help: str = "torch CPU threads.") -> Any:
    return processes(help)


def preset(help: str = PRESETS) -> Any:
    return typer.Option(help=help)


def device(help: str = "auto (cuda when present), cpu or cuda.") -> Any:
    return typer.Option(help=help)


def share(help: str) -> Any:
    """A probability or a share: 0 to 1."""
    return typer.Option(help=help, min=0.0, max=1.0)


def port(help: str) -> Any:
    return typer.Option(help=help, min=1, max=65535)
