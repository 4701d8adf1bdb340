"""What a run did, read from its own folder: where a PAWS run put its weight over D (`paws inspect
weights RUN`), and what any run's evaluation curve gives over its first steps (`paws inspect curve`).

A PAWS run that got past its advantage model keeps, in `checkpoints/last.pt`, the weights of
Eq. 5-9 it trains its policy on and their statistics (n_eff, lambda). `run_weights` reads them;
`weight_shares` splits them by segment start (`START_BINS`, steps into the episode) and by
behaviour level, beside the data's own shares, so a share of weight above the data's share is
where PAWS looked. `shares` is that split for any per-segment weights
(`experiments.diagnostics` uses it for the weights the oracle's own scores give).

`curve_cuts` reads a run's `metrics.jsonl` and reports the paper's two numbers (max of the moving
average, last point) of its success and return over the points up to each multiple of a budget of
steps (`trainer.learn.evaluation.summarise_by_budget`): one long run tells what shorter runs of the
same algorithm would have scored.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Optional

import numpy as np
import torch

from storage import db
from storage import runs as runstore
from storage.datasets import get_dataset, segment_arrays
from trainer.learn.evaluation import summarise_by_budget
from trainer.learn.metrics import read_history

START_BINS = (0, 32, 64, 96, 128, 160, 10**9)
"""Edges of the segment-start bins, in steps from the episode's start (the last bin is open)."""


class NoWeights(ValueError):
    """The folder holds no PAWS weights: not a run folder, another algorithm, or not trained yet."""


class NoCurve(ValueError):
    """The folder holds no evaluation point: not a run folder, or not evaluated yet."""


def shares(w: np.ndarray, groups: np.ndarray, edges: list[tuple[int, int]]) -> list[float]:
    """The share of the total weight `w` (K,) on the segments whose `groups` value is in each
    [lo, hi) of `edges`, rounded to 3 digits."""
    return [round(float(w[(groups >= lo) & (groups < hi)].sum() / w.sum()), 3) for lo, hi in edges]


def start_edges() -> list[tuple[int, int]]:
    return list(zip(START_BINS[:-1], START_BINS[1:]))


def bin_name(lo: int, hi: int) -> str:
    return f"{lo}-{hi - 1}" if hi < START_BINS[-1] else f"{lo}+"


def run_folder(run: str) -> Path:
    """The folder of `run`: a run id of the current store, or a run folder's path."""
    if run.isdigit():
        with db.session() as s:
            return runstore.run_folder(runstore.get_run(s, int(run)))
    folder = Path(run)
    if not folder.is_dir():
        raise NoWeights(f"{run}: neither a run id nor a run folder")
    return folder


def run_weights(folder: Path) -> tuple[dict[str, Any], np.ndarray, dict[str, float]]:
    """The run's config (its `config.json`), its per-segment weights (K,) (mean 1 over D) and their
    stats (`train/n_eff`, ...)."""
    ckpt = folder / "checkpoints" / "last.pt"
    if not ckpt.is_file():
        raise NoWeights(f"{folder}: no checkpoints/last.pt (not a run folder, or it has not trained yet)")
    state = torch.load(ckpt, map_location="cpu", weights_only=False)
    if "weights" not in state:
        raise NoWeights(f"{folder}: its checkpoint holds no PAWS weights (another algorithm?)")
    config = json.loads((folder / "config.json").read_text())
    return config, np.asarray(state["weights"]).mean(-1), dict(state["stats"])


@dataclass(frozen=True)
class Split:
    """The shares of the data (every segment counted once) and of the weight, group by group."""

    groups: list[str]
    data: list[float]
    weight: list[float]


@dataclass(frozen=True)
class WeightShares:
    run: str  # the run folder's name
    algo: str
    dataset_id: int
    segments: int
    n_eff: float
    n_eff_fraction: float
    stop_on: Optional[str]
    labeller: Optional[str]
    success: Optional[float]  # eval/success_rate/max_smoothed of its summary, if it has one
    by_start: Split
    by_level: Split


def weight_shares(folder: Path) -> WeightShares:
    """Where the PAWS run in `folder` put its weight: by segment start and by behaviour level,
    beside the data's shares (its dataset read from the current store)."""
    config, w, stats = run_weights(folder)
    cfg = config["config"]
    dataset_id = int(cfg["data"]["dataset_id"])
    with db.session() as s:
        meta = segment_arrays(get_dataset(s, dataset_id), ())
    if len(meta["start"]) != len(w):
        raise NoWeights(f"{folder}: {len(w)} weights but dataset {dataset_id} has {len(meta['start'])} segments "
                        "(a run of another data folder?)")
    summary_file = folder / "summary.json"
    summary = json.loads(summary_file.read_text()) if summary_file.is_file() else {}
    levels = [(lv, lv + 1) for lv in sorted(set(meta["level"].tolist()))]
    ones = np.ones_like(w)

    def split(groups: np.ndarray, edges: list[tuple[int, int]], names: list[str]) -> Split:
        return Split(names, shares(ones, groups, edges), shares(w, groups, edges))

    return WeightShares(
        run=folder.name, algo=config["algo"], dataset_id=dataset_id, segments=len(w),
        n_eff=float(stats["train/n_eff"]), n_eff_fraction=float(stats["train/n_eff_fraction"]),
        stop_on=cfg.get("stop_on"), labeller=cfg["data"].get("labeller"),
        success=summary.get("eval/success_rate/max_smoothed"),
        by_start=split(meta["start"], start_edges(), [bin_name(lo, hi) for lo, hi in start_edges()]),
        by_level=split(meta["level"], levels, [f"L{lo}" for lo, _ in levels]))


@dataclass(frozen=True)
class Cut:
    """A run's evaluation curve over its points up to `steps`: success and return, each the max of
    the moving average and the last point (success is NaN where the task reports none)."""

    steps: int
    success_max_smoothed: float
    success_last: float
    return_max_smoothed: float
    return_last: float


@dataclass(frozen=True)
class Curve:
    run: str  # the run folder's name
    algo: str
    dataset_id: int
    steps: int  # the step of its last evaluation point
    every: int  # its evaluation interval
    window: int  # the moving average's points
    cuts: list[Cut]


def curve_cuts(folder: Path, budget: int) -> Curve:
    """The run in `folder`'s evaluation curve summarised up to each multiple of `budget` steps and
    up to its last point (`summarise_by_budget`, the run's own moving-average window)."""
    config_file = folder / "config.json"
    if not config_file.is_file():
        raise NoCurve(f"{folder}: no config.json (not a run folder)")
    config = json.loads(config_file.read_text())
    history = read_history(folder)
    returns, success = history.get("eval/return", []), history.get("eval/success_rate", [])
    if not returns:
        raise NoCurve(f"{folder}: no evaluation point yet")
    if "config" not in config:  # a queued run's folder holds its request until it starts
        raise NoCurve(f"{folder}: its config.json is a request, not a started run's config")
    cfg = config["config"]
    window = int(cfg["eval"]["window"])
    by_return = summarise_by_budget(returns, budget, window)
    by_success = summarise_by_budget(success, budget, window)
    nan = {"max_smoothed": float("nan"), "last": float("nan")}
    return Curve(run=folder.name, algo=config["algo"], dataset_id=int(cfg["data"]["dataset_id"]),
                 steps=returns[-1][0], every=int(cfg["eval"]["every"]), window=window,
                 cuts=[Cut(upto, by_success.get(upto, nan)["max_smoothed"], by_success.get(upto, nan)["last"],
                           r["max_smoothed"], r["last"]) for upto, r in by_return.items()])
