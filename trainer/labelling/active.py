"""Active query selection: choose the next batch's pairs from the labels collected so far.

An ensemble of PAWS advantage models (the MLP of `trainer.algos.paws`, trained by its own
`train_advantage`, Eq. 1-3), each on a bootstrap resample of the labels with the pairs left out of
its resample as its held-out split, scores every segment of the dataset, A_m(tau). For a candidate
pair (tau_1, tau_2) member m's preference probability is p_m = sigma(A_m(tau_2) - A_m(tau_1)),
and the schemes rank candidates by
- `disagreement`: the variance of p_m over the members (PEBBLE's and B-Pref's disagreement);
- `entropy`: the binary entropy of the mean probability (closest to 1/2 first);
- `uniform`: no model; today's uniform sampling.
The optional diversity step keeps the `POOL` x n best candidates and picks n of them by greedy
k-center over pair features (the two segments' mean observation and action), so a batch does not
spend itself on near-copies of one uncertain pair.

Candidates are fresh pairs only (`storage.pairs.fresh_pairs`): a pair already in any batch of
the dataset, labelled or waiting in an open batch, is never proposed again. The selection record
stored on the batch (scheme, members, the label ids, the seed, the model options, ...) together
with the store's batches at the time determines the choice: the same record chooses the same pairs.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Optional

import numpy as np
import torch

from storage import db
from storage import labels as store
from storage.batchspec import ChosenPairs, fill_pending_batch
from storage.datasets import get_dataset, segment_arrays
from storage.pairs import fresh_pairs
from trainer import seeds
from trainer.algos import paws
from trainer.learn import maths
from trainer.learn.config import build, merge, to_dict
from trainer.learn.data import OfflineData
from trainer.learn.metrics import Tracker
from trainer.learn.policy import setup

log = logging.getLogger(__name__)

# A member is PAWS's advantage MLP, narrower and with fewer steps than a training run's, so that a
# five-member ensemble fits between two labelling rounds on a CPU.
# Members keep their best model on the pairs their resample left out (the held-out rule), as
# measured in experiments/active, whichever rule PAWS's own training defaults to.
MODEL_DEFAULTS: dict[str, Any] = {"mlp_hidden": 128, "mlp_layers": 3, "adv_max_steps": 300,
                                  "adv_min_steps": 50, "stop_on": "heldout", "runtime": {"threads": 1}}
CANDIDATES = 2000
"""Fresh candidate pairs scored per selection (at least POOL x the batch size)."""
POOL = 4
"""The diversity step picks the batch from the POOL x n best-scored candidates."""
Progress = Optional[Callable[[int, int], None]]


@dataclass
class Choice:
    pairs: np.ndarray  # (N, 2) segment indices, left and right
    scores: np.ndarray  # (N,) the scheme's score of each chosen pair (0 for uniform)
    record: dict[str, Any]  # the selection record, completed with what the choice used


def member_config(model: dict[str, Any], seed: int) -> paws.Config:
    """PAWS's Config for one member: its own options over MODEL_DEFAULTS, the MLP, this seed."""
    opts = merge(merge(MODEL_DEFAULTS, model), {"advantage_model": "mlp", "seed": seed})
    return build(paws.Config, opts)


def advantage_scores(cfg: paws.Config, data: OfflineData) -> tuple[np.ndarray, dict[str, float]]:
    """PAWS's advantage model (Eq. 1-3) fitted as `cfg` says on `data`'s training pairs (its
    held-out pairs for the held-out rule), and its score A(tau) of every segment of D: (K,), with
    what the fit logged (`train/adv_steps`, ...)."""
    device = setup(cfg.runtime, cfg.seed)
    net, info = paws.train_advantage(cfg, data, Tracker(), device)
    per_step = paws.score_all(net, data, cfg, device)  # (K, T)
    return maths.segment_scores(torch.as_tensor(per_step), cfg.gamma).numpy(), info


def _split(prefs: dict[str, np.ndarray], idx: np.ndarray) -> dict[str, np.ndarray]:
    return {k: v[idx] for k, v in prefs.items()}


def ensemble_scores(obs: np.ndarray, action: np.ndarray, prefs: dict[str, np.ndarray], *,
                    members: int, seed: int, model: Optional[dict[str, Any]] = None,
                    progress: Progress = None) -> np.ndarray:
    """A_m(tau) for every member m and segment tau of D: (M, K). Member m learns from a bootstrap
    resample of the labelled pairs (`seeds.member_rng`), holding out the pairs it left out."""
    n = len(prefs["label"])
    if n == 0:
        raise ValueError("no labelled pairs to learn the ensemble from")
    out = []
    for m in range(members):
        rng = seeds.member_rng(seed, m)
        boot = rng.integers(0, n, size=n)
        oob = np.setdiff1d(np.arange(n), boot) if n >= 10 else np.arange(0)
        cfg = member_config(model or {}, int(rng.integers(0, 2**31 - 1)))
        data = OfflineData(task="", obs=obs, action=action, train=_split(prefs, boot),
                           val=_split(prefs, oob), n_labels=n)
        out.append(advantage_scores(cfg, data)[0])
        if progress is not None:
            progress(m + 1, members)
    return np.stack(out)


def preference_probs(scores: np.ndarray, pairs: np.ndarray) -> np.ndarray:
    """sigma(A_m(tau_2) - A_m(tau_1)) per member and pair: (M, K), (C, 2) -> (M, C)."""
    gap = scores[:, pairs[:, 1]] - scores[:, pairs[:, 0]]
    return 1.0 / (1.0 + np.exp(-gap))


def disagreement(probs: np.ndarray) -> np.ndarray:
    """The members' variance of the preference probability: (M, C) -> (C,)."""
    return probs.var(axis=0)


def entropy(probs: np.ndarray) -> np.ndarray:
    """The binary entropy (nats) of the members' mean preference probability: (M, C) -> (C,)."""
    p = np.clip(probs.mean(axis=0), 1e-12, 1 - 1e-12)
    return -(p * np.log(p) + (1 - p) * np.log(1 - p))


def pair_features(obs: np.ndarray, action: np.ndarray, pairs: np.ndarray) -> np.ndarray:
    """Per pair, the sum and absolute difference of its two segments' standardised mean
    observation and action (the same whichever is left): (C, 2F)."""
    f = np.concatenate([obs.mean(axis=1), action.mean(axis=1)], axis=-1).astype(np.float64)  # (K, F)
    f = (f - f.mean(0)) / np.where(f.std(0) > 0, f.std(0), 1.0)
    a, b = f[pairs[:, 0]], f[pairs[:, 1]]
    return np.concatenate([a + b, np.abs(a - b)], axis=-1)


def k_center(x: np.ndarray, k: int, first: int = 0) -> np.ndarray:
    """Greedy k-center: start at `first`, then always the point farthest from those chosen.
    Returns k distinct indices into x (C, F), k <= C."""
    if not 1 <= k <= len(x):
        raise ValueError(f"k-center needs 1 <= k <= {len(x)} points, got k = {k}")
    chosen = [first]
    dist = ((x - x[first]) ** 2).sum(axis=1)
    dist[first] = -np.inf
    while len(chosen) < k:
        i = int(np.argmax(dist))
        chosen.append(i)
        dist = np.minimum(dist, ((x - x[i]) ** 2).sum(axis=1))
        dist[chosen] = -np.inf
    return np.array(chosen, dtype=np.int64)


def choose_pairs(dataset_id: int, n_pairs: int, record: dict[str, Any],
                 model: Optional[dict[str, Any]] = None, progress: Progress = None) -> Choice:
    """`n_pairs` fresh pairs of the dataset chosen as `record` (`storage.labels.selection_record`)
    says; `model` overrides the members' options (kept in the completed record)."""
    scheme, seed, diverse = record["scheme"], int(record["seed"]), bool(record["diversity"])
    model = merge(record.get("model", {}), model or {})
    with db.session() as s:
        ds = get_dataset(s, dataset_id)
        used = store.used_pairs(s, dataset_id=dataset_id)
        prefs = None if scheme == "uniform" else store.selection_labels(
            s, dataset_id=dataset_id, label_ids=record["label_ids"])
    wanted = n_pairs if scheme == "uniform" and not diverse else max(
        int(record.get("candidates", CANDIDATES)), POOL * n_pairs)
    cands = fresh_pairs(ds.n_segments, wanted, used, seeds.rng(seed, seeds.SELECTION_CANDIDATES))
    if len(cands) < n_pairs:
        raise ValueError(f"dataset {dataset_id} has {len(cands)} pair(s) in no batch yet; "
                         f"{n_pairs} were asked for")
    segs = segment_arrays(ds, ("obs", "action")) if prefs is not None or diverse else None
    done: dict[str, Any] = {}
    if prefs is None:
        score, order = np.zeros(len(cands)), np.arange(len(cands))
    else:
        assert segs is not None
        member_scores = ensemble_scores(segs["obs"].astype(np.float32), segs["action"].astype(np.float32),
                                        prefs, members=int(record["members"]), seed=seed, model=model,
                                        progress=progress)
        probs = preference_probs(member_scores, cands)
        score = disagreement(probs) if scheme == "disagreement" else entropy(probs)
        order = np.argsort(-score, kind="stable")
        resolved = to_dict(member_config(model, 0))
        done["model"] = {k: resolved[k] for k in ("mlp_hidden", "mlp_layers", "adv_lr", "adv_batch",
                                                  "adv_max_steps", "adv_min_steps", "adv_check_every",
                                                  "stop_accuracy", "stop_on", "gamma", "runtime")}
    if diverse:
        assert segs is not None
        pool = order[:POOL * n_pairs]
        chosen = pool[k_center(pair_features(segs["obs"], segs["action"], cands[pool]), n_pairs)]
    else:
        chosen = order[:n_pairs]
    done.update(candidates=len(cands), excluded_pairs=len(used),
                score_chosen_mean=float(score[chosen].mean()), score_candidates_mean=float(score.mean()))
    return Choice(cands[chosen], score[chosen], {**record, **done})


def select_batch(dataset_id: int, n_pairs: int, scheme: str, from_batches: list[int], *,
                 members: int = 5, diversity: bool = False, seed: int = 0,
                 model: Optional[dict[str, Any]] = None, progress: Progress = None) -> Choice:
    """Check the request against the store and choose the pairs (in this process)."""
    with db.session() as s:
        record = store.selection_record(s, dataset_id=dataset_id, scheme=scheme, from_batches=from_batches,
                                        members=members, diversity=diversity, seed=seed)
    return choose_pairs(dataset_id, n_pairs, record, model=model, progress=progress)


def fill_pending(batch_id: int, progress: Progress = None, attempts: int = 3) -> dict[str, Any]:
    """The `select` job: choose a pending batch's pairs as its record says, store them and queue
    their clips' render (where the batch has a clip view). The batch is marked `failed`, with
    the reason, when they cannot be chosen. Returns a summary for the job's result."""
    with db.session() as s:
        batch = store.get_batch(s, batch_id)
    if batch.status != "pending":  # a re-run of a job whose batch is already filled
        return {"batch_id": batch_id, "status": batch.status}
    record = batch.selection
    if record is None:
        raise ValueError(f"batch {batch_id} has no selection record")
    try:
        for attempt in range(attempts):
            choice = choose_pairs(batch.dataset_id, batch.n_pairs, record, progress=progress)
            try:
                with db.session() as s:
                    render = fill_pending_batch(s, batch_id=batch_id, chosen=ChosenPairs(
                        [(int(a), int(b)) for a, b in choice.pairs], selection=choice.record))
                break
            except store.PairsTaken:  # another selection stored some of them first: choose again
                if attempt == attempts - 1:
                    raise
                log.info("batch %s: chosen pairs were taken meanwhile; choosing again", batch_id)
        render_job = None if render is None else render.id
    except Exception as e:
        with db.session() as s:
            store.fail_batch(s, batch_id=batch_id, error=f"{type(e).__name__}: {e}")
        raise
    return {"batch_id": batch_id, "status": "ready", "pairs": int(len(choice.pairs)),
            "render_job_id": render_job, "score_chosen_mean": choice.record["score_chosen_mean"]}
