"""The offline data every algorithm trains on: all segments of a dataset and the chosen labels.

- `D`: every segment of the dataset, `obs` (K, T, D_obs) and `action` (K, T, D_act), labelled or
  not (the paper's offline segment set D).
- Preferences: index pairs (seg_1, seg_2) into D with `label` = P[segment 2 preferred]
  (docs/concepts.md), split into a training and a held-out part (for early stopping, Eq. 3).
- Batches are dicts keyed obs_1, action_1, obs_2, action_2, label with arrays (B, T, D) and
  label (B,).

Which labels: a batch or several, a labeller (human or oracle teacher), all human labels, or combinations;
with none given, every label of the dataset.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Optional

import numpy as np
import torch

from storage import db
from storage.datasets import get_dataset, segment_arrays
from storage.export_format import load_cpl
from storage.labels import preference_arrays, selected_label_rows
from storage.quality import labeller_filter
from trainer import seeds

log = logging.getLogger(__name__)


@dataclass
class DataConfig:
    dataset_id: int = 0
    """The dataset whose segments form D and whose labels are used."""
    batch_id: Optional[int] = None
    """Only labels of this batch of comparisons."""
    batch_ids: Optional[list[int]] = None
    """Only labels of these batches (in the order given), e.g. the rounds of an active selection."""
    labeller: Optional[str] = None
    """Only labels by this labeller (an annotator's or an oracle teacher's name)."""
    labeller_kind: Optional[str] = None
    """Only labels by this kind of labeller: `human` (all human labels) or `oracle`."""
    min_gold_accuracy: Optional[float] = None
    """Only labels of labellers whose accuracy on the selected labels' gold pairs is at least this."""
    max_pairs: Optional[int] = None
    """Use at most this many labelled pairs (the first in batch order)."""
    val_fraction: float = 0.1
    """Fraction of the labelled pairs held out for early stopping of reward/advantage models."""
    cpl_file: Optional[str] = None
    """Train on a `cpl` export file instead of the store: D is its 2N segments and the pairs are
    (i, N + i) with the file's labels; no store is opened (the selectors above do not apply)."""
    task: Optional[str] = None
    """The task to evaluate in when training from `cpl_file` (a dataset in the store names its own)."""


@dataclass
class OfflineData:
    task: str
    obs: np.ndarray  # (K, T, D_obs) every segment of D
    action: np.ndarray  # (K, T, D_act)
    train: dict[str, np.ndarray]  # seg_1, seg_2 (N,) int, label (N,) float
    val: dict[str, np.ndarray]  # the held-out pairs, same keys
    n_labels: int

    @property
    def obs_dim(self) -> int:
        return int(self.obs.shape[-1])

    @property
    def action_dim(self) -> int:
        return int(self.action.shape[-1])


def load(cfg: DataConfig, seed: int) -> OfflineData:
    if not 0.0 <= cfg.val_fraction < 1.0:
        raise ValueError(f"val_fraction must be in [0, 1), got {cfg.val_fraction}")
    if cfg.labeller_kind not in (None, "human", "oracle"):
        raise ValueError(f"labeller_kind must be human or oracle, got {cfg.labeller_kind!r}")
    if cfg.cpl_file is not None:
        task, segs, prefs = _from_cpl_file(cfg.cpl_file, cfg.task)
    else:
        with db.session() as s:
            ds = get_dataset(s, cfg.dataset_id)
            if cfg.batch_id is not None and cfg.batch_ids is not None:
                raise ValueError("give data.batch_id or data.batch_ids, not both")
            rows = selected_label_rows(s, dataset_id=cfg.dataset_id, batch_id=cfg.batch_id, batch_ids=cfg.batch_ids,
                                       labeller=cfg.labeller, labeller_kind=cfg.labeller_kind)
        if cfg.min_gold_accuracy is not None:
            rows, record = labeller_filter(rows, cfg.min_gold_accuracy)
            log.info("labellers kept %s, dropped %s (gold accuracy >= %s)", sorted(record["kept"]),
                     sorted(record["dropped"]), cfg.min_gold_accuracy)
        task, segs, prefs = ds.task, segment_arrays(ds, ("obs", "action")), preference_arrays(rows)
    if cfg.max_pairs is not None:
        prefs = {k: v[:cfg.max_pairs] for k, v in prefs.items()}
    n = len(prefs["label"])
    rng = seeds.rng(seed, seeds.PREFERENCE_SPLIT)
    order = rng.permutation(n)
    n_val = int(round(cfg.val_fraction * n)) if n >= 10 else 0
    val_idx, train_idx = order[:n_val], order[n_val:]
    return OfflineData(
        task=task,
        obs=segs["obs"].astype(np.float32),
        action=segs["action"].astype(np.float32),
        train={k: v[train_idx] for k, v in prefs.items()},
        val={k: v[val_idx] for k, v in prefs.items()},
        n_labels=n,
    )


def _from_cpl_file(path: str, task: Optional[str]) -> tuple[str, dict[str, np.ndarray], dict[str, np.ndarray]]:
    """A cpl export as D (its first segments, then its second ones) and the pairs (i, N + i)."""
    if task is None:
        raise ValueError("training from data.cpl_file needs data.task, the task to evaluate in")
    z = load_cpl(path)
    n = len(z["label"])
    segs = {"obs": np.concatenate([z["obs_1"], z["obs_2"]]),  # (2N, T, D_obs)
            "action": np.concatenate([z["action_1"], z["action_2"]])}  # (2N, T, D_act)
    prefs = {"seg_1": np.arange(n, dtype=np.int64), "seg_2": np.arange(n, 2 * n, dtype=np.int64),
             "label": z["label"]}
    return task, segs, prefs


def pair_batch(data: OfflineData, pairs: dict[str, np.ndarray], idx: np.ndarray,
               device: torch.device) -> dict[str, torch.Tensor]:
    """The pairs at `idx` as tensors: obs_1/action_1/obs_2/action_2 (B, T, D), label (B,)."""
    s1, s2 = pairs["seg_1"][idx], pairs["seg_2"][idx]
    return {
        "obs_1": torch.as_tensor(data.obs[s1], device=device),  # (B, T, D_obs)
        "action_1": torch.as_tensor(data.action[s1], device=device),  # (B, T, D_act)
        "obs_2": torch.as_tensor(data.obs[s2], device=device),  # (B, T, D_obs)
        "action_2": torch.as_tensor(data.action[s2], device=device),  # (B, T, D_act)
        "label": torch.as_tensor(pairs["label"][idx], device=device),  # (B,)
    }


def segment_batch(data: OfflineData, idx: np.ndarray, device: torch.device) -> dict[str, torch.Tensor]:
    """Segments of D at `idx`: obs (B, T, D_obs), action (B, T, D_act)."""
    return {"obs": torch.as_tensor(data.obs[idx], device=device),
            "action": torch.as_tensor(data.action[idx], device=device)}


def batch_indices(n: int, size: int, rng: np.random.Generator) -> np.ndarray:
    """`size` indices in [0, n), without replacement when possible."""
    if n < 1:
        raise ValueError("no data to draw a batch from")
    return rng.choice(n, size=size, replace=size > n)
