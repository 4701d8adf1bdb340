"""The `minari` export: a dataset's rollouts as a Minari dataset (https://minari.farama.org), with
its segments and labels as side files, and `paws import` of such an export.

Only the CLI uses this module, and Minari (which imports gymnasium) is imported inside its
functions: the server process never loads it.

An export `OUT` is a Minari datasets folder: `MINARI_DATASETS_PATH=OUT` makes
`minari.load_dataset("paws/<task>-d<id>-v0")` find it. Inside `OUT/paws/<task>-d<id>-v0/`:
- `data/` Minari's own files (`main_data.hdf5`, `metadata.json`): one Minari episode per rollout
  episode of H steps, with observations (H+1, D) (PAWS records the observation before each action,
  not the one after the last: the last observation is repeated and `infos["recorded"]` is False
  there), actions (H, A), rewards (H,), terminations (all False: MetaWorld never terminates) and
  truncations (True at the last step), and in `infos`, per observation (H+1, ...): `obs_full`,
  `success`, the simulator state `qpos`, `qvel`, `mocap_pos`, `mocap_quat` (the last repeated), and
  the episode's `layout`, `episode_seed` and `level` (repeated), enough to re-render every frame.
- `paws/`: `segments.npz` (episode, start of every segment), `labels.csv` (the columns of a `paws`
  export's) and `paws.json` (task, env spec, segment length, fps, behaviour levels, batches), named
  in the Minari metadata under `paws` (paths relative to the dataset folder).
"""

from __future__ import annotations

import json
import os
import shutil
import uuid
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Optional

import numpy as np
from sqlmodel import Session

from storage import labels as store
from storage.arrays import (
    ROLLOUT_EPISODE_KEYS,
    ROLLOUT_STEP_KEYS,
    CorruptDataError,
    check_shapes,
    load_npz,
    save_npz,
)
from storage.datasets import (
    FORMAT_VERSION,
    LABEL_CONVENTION,
    load_metadata,
    load_rollouts,
    load_segments,
    new_stage_dir,
    register_staged,
    write_metadata,
)
from storage.export import _import_labels, _write_label_table, export_target
from storage.export_format import check_label_table, read_label_table
from storage.models import Dataset, utcnow

MINARI_FORMAT_VERSION = 1
NAMESPACE = "paws"
SIDE_DIR = "paws"
SIDE_FILES = {"segments": "paws/segments.npz", "labels": "paws/labels.csv", "metadata": "paws/paws.json"}
# per-step rollout fields carried in infos (obs and action are Minari's own fields, reward too)
INFO_STEP_KEYS = tuple(k for k in ROLLOUT_STEP_KEYS if k not in ("obs", "action", "reward"))


def dataset_id_for(ds: Dataset) -> str:
    return f"{NAMESPACE}/{ds.task}-d{ds.id}-v0"


@contextmanager
def _datasets_root(root: Path) -> Iterator[None]:
    """Minari finds its datasets folder in MINARI_DATASETS_PATH only: point it at `root` meanwhile."""
    old = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(root)
    try:
        yield
    finally:
        if old is None:
            os.environ.pop("MINARI_DATASETS_PATH", None)
        else:
            os.environ["MINARI_DATASETS_PATH"] = old


def _last_repeated(a: np.ndarray) -> np.ndarray:
    return np.concatenate([a, a[-1:]], axis=0)


def export_minari(s: Session, *, dataset_id: int, out: Path, batch_id: Optional[int] = None,
                  command: Optional[str] = None) -> Path:
    """Write the dataset's rollouts as a Minari dataset and its labels (all, or one batch's) as
    side files under `out`, a new path; returns the Minari dataset's folder."""
    import gymnasium as gym
    import minari
    from minari.data_collector import EpisodeBuffer

    out, ds = export_target(s, dataset_id=dataset_id, out=out, batch_id=batch_id)
    meta = load_metadata(ds)
    roll = load_rollouts(ds)
    segs = load_segments(ds, roll)
    rows = store.label_rows(s, dataset_id=dataset_id, batch_id=batch_id)
    batches = [store.get_batch(s, b) for b in sorted({r.batch_id for r in rows})]
    mid = dataset_id_for(ds)
    n_ep, horizon = roll["obs"].shape[:2]
    buffers = []
    for e in range(n_ep):
        infos = {k: _last_repeated(roll[k][e]) for k in INFO_STEP_KEYS}  # (H+1, ...)
        for k in ROLLOUT_EPISODE_KEYS:
            infos[k] = np.repeat(roll[k][e][None], horizon + 1, axis=0)  # (H+1, ...)
        infos["recorded"] = np.arange(horizon + 1) < horizon
        truncations = np.zeros(horizon, dtype=bool)
        truncations[-1] = True
        buffers.append(EpisodeBuffer(
            id=e, seed=int(roll["episode_seed"][e]), observations=_last_repeated(roll["obs"][e]),
            actions=roll["action"][e], rewards=roll["reward"][e].astype(np.float64),
            terminations=np.zeros(horizon, dtype=bool), truncations=truncations, infos=infos))
    obs_space = gym.spaces.Box(-np.inf, np.inf, shape=roll["obs"].shape[2:], dtype=roll["obs"].dtype)
    act_space = gym.spaces.Box(-1.0, 1.0, shape=roll["action"].shape[2:], dtype=roll["action"].dtype)
    paws_meta = {
        "format_version": MINARI_FORMAT_VERSION, "task": ds.task, "env_spec": meta["env_spec"],
        "segment_len": ds.segment_len, "fps": meta["fps"], "seed": ds.seed, "label_convention": LABEL_CONVENTION,
        "levels": meta.get("levels", []),
        "batches": [{"name": b.name, "scheme": b.scheme, "seed": b.seed, "n_pairs": b.n_pairs,
                     "labels_per_pair": b.labels_per_pair,
                     **({} if b.selection is None else {"selection": b.selection})} for b in batches],
        "counts": {"episodes": int(n_ep), "segments": ds.n_segments, "labels": len(rows)},
        "source_dataset": {"name": ds.name, "id": ds.id, "batch_id": batch_id},
        "exported_at": utcnow().isoformat(), "command": command,
    }
    tmp = out.parent / f".{out.name}.part-{uuid.uuid4().hex[:6]}"
    tmp.mkdir(parents=True)
    try:
        with _datasets_root(tmp), warnings.catch_warnings():
            # Minari warns of every optional field left out (author, permalink, env spec: PAWS
            # datasets have no registered gymnasium env); one line per export is the CLI's output
            warnings.simplefilter("ignore", UserWarning)
            mds = minari.create_dataset_from_buffers(
                mid, buffers, observation_space=obs_space, action_space=act_space, algorithm_name="paws-studio",
                description=f"PAWS Studio dataset {ds.name}: {n_ep} rollouts of {ds.task}, {ds.n_segments} "
                            f"segments of {ds.segment_len} steps, {len(rows)} preference labels (side files)",
                data_format="hdf5")
            folder = Path(mds.storage.data_path).parent
            (folder / SIDE_DIR).mkdir()
            save_npz(folder / SIDE_FILES["segments"], {"episode": segs["episode"], "start": segs["start"]})
            _write_label_table(folder / SIDE_FILES["labels"], rows)
            (folder / SIDE_FILES["metadata"]).write_text(json.dumps(paws_meta, indent=2, sort_keys=True, default=str))
            mds.storage.update_metadata({"paws": json.dumps({"format_version": MINARI_FORMAT_VERSION,
                                                             "files": SIDE_FILES, "task": ds.task})})
        os.replace(tmp, out)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return out / mid


def find_minari_dataset(path: Path) -> Optional[Path]:
    """The Minari dataset folder of a `minari` export at `path` (the export, or the dataset folder
    inside it), None when `path` is not one; nothing is imported."""
    path = Path(path)
    if (path / "data" / "metadata.json").is_file():
        return path
    found = sorted(p.parent.parent for p in path.glob(f"{NAMESPACE}/*/data/metadata.json")) if path.is_dir() else []
    if len(found) > 1:
        raise CorruptDataError(f"{path} holds {len(found)} Minari datasets; import one of them: "
                               + ", ".join(str(f) for f in found))
    return found[0] if found else None


def read_minari(folder: Path) -> tuple[dict[str, Any], dict[str, np.ndarray], dict[str, np.ndarray],
                                       list[dict[str, str]]]:
    """A `minari` export's paws metadata, rollouts (E, H, ...), segments and label table, checked
    whole (CorruptDataError naming what is wrong)."""
    from minari.dataset.minari_dataset import MinariDataset

    raw = json.loads((folder / "data" / "metadata.json").read_text())
    if "paws" not in raw:
        raise CorruptDataError(f"{folder} is a Minari dataset without PAWS side files (no 'paws' in its metadata)")
    ref = json.loads(raw["paws"])
    if ref.get("format_version") != MINARI_FORMAT_VERSION:
        raise CorruptDataError(f"{folder}: minari export format version {ref.get('format_version')!r}; this "
                               f"PAWS Studio reads version {MINARI_FORMAT_VERSION}")
    for f in SIDE_FILES.values():
        if not (folder / f).is_file():
            raise CorruptDataError(f"{folder} lacks its side file {f}")
    meta = json.loads((folder / SIDE_FILES["metadata"]).read_text())
    try:
        episodes = list(MinariDataset(folder / "data").iterate_episodes())
    except Exception as e:  # h5py and Minari raise many kinds on a damaged file
        raise CorruptDataError(f"{folder}: cannot read the Minari episodes: {type(e).__name__}: {e}") from e
    if not episodes:
        raise CorruptDataError(f"{folder}: the Minari dataset has no episodes")
    roll: dict[str, list[np.ndarray]] = {k: [] for k in ROLLOUT_STEP_KEYS + ROLLOUT_EPISODE_KEYS}
    for ep in episodes:
        h = len(ep.actions)
        missing = [k for k in (*INFO_STEP_KEYS, *ROLLOUT_EPISODE_KEYS, "recorded") if k not in ep.infos]
        if missing:
            raise CorruptDataError(f"{folder}: episode {ep.id} lacks infos {missing}")
        roll["obs"].append(np.asarray(ep.observations)[:h])
        roll["action"].append(np.asarray(ep.actions))
        roll["reward"].append(np.asarray(ep.rewards))
        for k in INFO_STEP_KEYS:
            roll[k].append(np.asarray(ep.infos[k])[:h])
        for k in ROLLOUT_EPISODE_KEYS:
            roll[k].append(np.asarray(ep.infos[k])[0])
    if len({len(a) for a in roll["action"]}) != 1:
        raise CorruptDataError(f"{folder}: episodes of different lengths; PAWS datasets have one horizon")
    rollouts = {k: np.stack(v) for k, v in roll.items()}
    rollouts["reward"] = rollouts["reward"].astype(np.float32)
    n_ep, horizon = check_shapes(rollouts, step_keys=ROLLOUT_STEP_KEYS, item_keys=ROLLOUT_EPISODE_KEYS,
                                 what=f"{folder} episodes")
    segs = load_npz(folder / SIDE_FILES["segments"])
    if set(segs) != {"episode", "start"} or segs["episode"].shape != segs["start"].shape:
        raise CorruptDataError(f"{folder}/{SIDE_FILES['segments']}: expected equal-length 'episode' and 'start'")
    t = int(meta["segment_len"])
    ep_i, start = segs["episode"], segs["start"]
    bad = np.flatnonzero((ep_i < 0) | (ep_i >= n_ep) | (start < 0) | (start + t > horizon))
    if len(bad):
        raise CorruptDataError(f"{folder}: segment {int(bad[0])} lies outside {n_ep} episodes of {horizon} steps")
    table = read_label_table(folder / SIDE_FILES["labels"])
    check_label_table(table, len(ep_i), f"{folder}/{SIDE_FILES['labels']}")
    names = {b["name"] for b in meta.get("batches", [])}
    unknown = sorted({r["batch"] for r in table} - names)
    if unknown:
        raise CorruptDataError(f"{folder}/{SIDE_FILES['labels']} names batches {unknown} that paws.json does not list")
    return meta, rollouts, {"episode": ep_i.astype(np.int64), "start": start.astype(np.int64)}, table


def import_minari(s: Session, path: Path) -> Dataset:
    """Bring a `minari` export into this data folder as a new dataset with the same episodes,
    segments, batches and labels. Everything is checked before anything is written."""
    folder = find_minari_dataset(path)
    if folder is None:
        raise CorruptDataError(f"{path} is not a minari export")
    meta, rollouts, segs, table = read_minari(folder)
    n_ep, horizon = rollouts["obs"].shape[:2]
    name = f"{meta['task']}__import__{utcnow():%Y%m%d-%H%M%S}-{uuid.uuid4().hex[:6]}"
    ds_meta = {
        "format_version": FORMAT_VERSION, "name": name, "task": meta["task"],
        "env_spec": dict(meta["env_spec"], horizon=int(horizon)), "segment_len": int(meta["segment_len"]),
        "fps": meta["fps"], "seed": meta.get("seed", 0), "label_convention": LABEL_CONVENTION,
        "levels": meta.get("levels", []),
        "counts": {"episodes": int(n_ep), "segments": len(segs["episode"]), "steps": int(n_ep * horizon)},
        "imported_from": {"path": str(Path(path).resolve()), "format": "minari",
                          "source_dataset": meta.get("source_dataset")},
        "created_at": utcnow().isoformat(), "generator": "paws import (minari)",
    }
    batch_info = {b["name"]: b for b in meta.get("batches", [])}
    stage = new_stage_dir()
    try:
        save_npz(stage / "rollouts.npz", rollouts)
        save_npz(stage / "segments.npz", segs)
        write_metadata(stage, ds_meta)
        return register_staged(s, stage, ds_meta, source="imported",
                               fill=lambda ds: _import_labels(s, ds, table, batch_info))
    finally:
        shutil.rmtree(stage, ignore_errors=True)
