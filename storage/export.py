"""Exports of a labelled dataset, and import of a `paws` export into another data folder.

- `paws`: a folder with metadata.json, segments.npz (every segment of the dataset as (K, T, ...)
  arrays with the simulator state to re-render them) and labels.csv (one row per label: pair,
  batch, seg_1, seg_2, labeller, labeller_kind, choice, label, shown_at, answered_at, response_ms).
- `cpl`: one .npz with obs_1, action_1, obs_2, action_2 shaped (N, T, D) and label (N,), 1.0 =
  segment 2 preferred, 0.5 = equal; skips are left out.

An imported dataset keeps its segments as episodes of length T (segment k = episode k, start 0),
so exporting it again gives the same arrays and the same label table.
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import uuid
from datetime import datetime
from pathlib import Path
from typing import Optional

import numpy as np
from sqlmodel import Session

from storage import labels as store
from storage.arrays import CorruptDataError, load_npz, save_npz
from storage.datasets import (
    FORMAT_VERSION,
    LABEL_CONVENTION,
    ROLLOUT_EPISODE_KEYS,
    ROLLOUT_STEP_KEYS,
    get_dataset,
    load_metadata,
    new_stage_dir,
    register_staged,
    segment_arrays,
    write_metadata,
)
from storage.models import Dataset, row_id, utcnow

FORMATS = ("paws", "cpl")
EXPORT_KIND = "paws-export"
LABEL_COLUMNS = ("pair", "batch", "seg_1", "seg_2", "labeller", "labeller_kind", "choice", "label",
                 "shown_at", "answered_at", "response_ms")


def export(s: Session, *, dataset_id: int, out: Path, fmt: str,
           batch_id: Optional[int] = None) -> Path:
    if fmt not in FORMATS:
        raise ValueError(f"unknown export format {fmt!r}; expected one of {', '.join(FORMATS)}")
    out = Path(out)
    if out.exists():
        raise FileExistsError(f"export path {out} already exists; choose a new path")
    ds = get_dataset(s, dataset_id)
    if batch_id is not None:
        batch = store.get_batch(s, batch_id)
        if batch.dataset_id != dataset_id:
            raise ValueError(f"batch {batch_id} belongs to dataset {batch.dataset_id}, not {dataset_id}")
    rows = store.label_rows(s, dataset_id=dataset_id, batch_id=batch_id)
    if fmt == "cpl":
        _export_cpl(ds, rows, out)
    else:
        batches = [store.get_batch(s, b) for b in sorted({r.batch_id for r in rows})]
        info = [{"name": b.name, "scheme": b.scheme, "seed": b.seed, "n_pairs": b.n_pairs,
                 "labels_per_pair": b.labels_per_pair} for b in batches]
        _export_paws(ds, rows, out, batch_id, info)
    return out


def _export_cpl(ds: Dataset, rows: list[store.LabelRow], out: Path) -> None:
    prefs = store.preference_arrays(rows)
    if len(prefs["label"]) == 0:
        raise ValueError(f"dataset {ds.id} has no labels to export")
    used = np.unique(np.concatenate([prefs["seg_1"], prefs["seg_2"]]))
    segs = segment_arrays(ds, ("obs", "action"), indices=used)
    where = {int(k): i for i, k in enumerate(used)}
    i1 = np.array([where[int(k)] for k in prefs["seg_1"]])
    i2 = np.array([where[int(k)] for k in prefs["seg_2"]])
    out.parent.mkdir(parents=True, exist_ok=True)
    save_npz(out, {  # each (N, T, D), label (N,)
        "obs_1": segs["obs"][i1], "action_1": segs["action"][i1],
        "obs_2": segs["obs"][i2], "action_2": segs["action"][i2],
        "label": prefs["label"],
    })
    # np.savez appends .npz when missing; keep the path the caller asked for.
    if not out.exists() and out.with_name(out.name + ".npz").exists():
        os.replace(out.with_name(out.name + ".npz"), out)


def _export_paws(ds: Dataset, rows: list[store.LabelRow], out: Path, batch_id: Optional[int],
                 batches: list[dict]) -> None:
    meta = load_metadata(ds)
    segs = segment_arrays(ds, ROLLOUT_STEP_KEYS)
    # (episode, start) point into this store's rollouts; an export stands on its own without them.
    del segs["episode"], segs["start"]
    tmp = out.parent / f".{out.name}.part-{uuid.uuid4().hex[:6]}"
    tmp.mkdir(parents=True)
    try:
        save_npz(tmp / "segments.npz", segs)
        _write_label_table(tmp / "labels.csv", rows)
        export_meta = {
            "format_version": FORMAT_VERSION, "kind": EXPORT_KIND, "task": ds.task,
            "segment_len": ds.segment_len, "env_spec": meta["env_spec"], "fps": meta["fps"],
            "label_convention": LABEL_CONVENTION, "levels": meta.get("levels", []),
            "counts": {"segments": ds.n_segments, "labels": len(rows)}, "batches": batches,
            "source_dataset": {"name": ds.name, "id": ds.id, "batch_id": batch_id},
            "exported_at": utcnow().isoformat(), "seed": ds.seed,
        }
        write_metadata(tmp, export_meta)
        os.replace(tmp, out)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _fmt_time(t: Optional[datetime]) -> str:
    return t.isoformat() if t else ""


def _write_label_table(path: Path, rows: list[store.LabelRow]) -> None:
    pair_of: dict[int, int] = {}
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(LABEL_COLUMNS)
        for r in rows:
            pair = pair_of.setdefault(r.comparison_id, len(pair_of))
            lab = store.choice_to_label(r.choice)
            w.writerow([pair, r.batch_name, r.seg_1, r.seg_2, r.labeller, r.labeller_kind, r.choice,
                        "" if lab is None else lab, _fmt_time(r.shown_at), _fmt_time(r.answered_at),
                        "" if r.response_ms is None else r.response_ms])


def read_label_table(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        if tuple(reader.fieldnames or ()) != LABEL_COLUMNS:
            raise CorruptDataError(f"{path}: columns {reader.fieldnames}, expected {list(LABEL_COLUMNS)}")
        return list(reader)


def import_export(s: Session, path: Path) -> Dataset:
    """Bring a `paws` export into this data folder as a new dataset with its batches and labels."""
    path = Path(path)
    if not path.is_dir():
        raise CorruptDataError(f"{path} is not a paws export folder")
    meta_file = path / "metadata.json"
    if not meta_file.is_file():
        raise CorruptDataError(f"{path} has no metadata.json")
    try:
        meta = json.loads(meta_file.read_text())
    except json.JSONDecodeError as e:
        raise CorruptDataError(f"{meta_file} is not valid JSON: {e}") from e
    if meta.get("kind") != EXPORT_KIND or meta.get("format_version") != FORMAT_VERSION:
        raise CorruptDataError(f"{path} is not a paws export of format version {FORMAT_VERSION}")
    segs = load_npz(path / "segments.npz")
    missing = [k for k in ROLLOUT_STEP_KEYS + ROLLOUT_EPISODE_KEYS if k not in segs]
    if missing:
        raise CorruptDataError(f"{path}/segments.npz lacks {missing}")
    table = read_label_table(path / "labels.csv")
    k, t = segs["obs"].shape[:2]
    if k != meta["counts"]["segments"] or t != meta["segment_len"]:
        raise CorruptDataError(f"{path}: segments are {segs['obs'].shape[:2]}, metadata says "
                               f"({meta['counts']['segments']}, {meta['segment_len']})")

    name = f"{meta['task']}__import__{utcnow():%Y%m%d-%H%M%S}-{uuid.uuid4().hex[:6]}"
    spec = dict(meta["env_spec"], horizon=t)  # an imported episode is one segment long
    rollouts = {key: segs[key] for key in ROLLOUT_STEP_KEYS + ROLLOUT_EPISODE_KEYS}
    ds_meta = {
        "format_version": FORMAT_VERSION, "name": name, "task": meta["task"], "env_spec": spec,
        "segment_len": t, "fps": meta["fps"], "seed": meta.get("seed", 0),
        "label_convention": LABEL_CONVENTION, "levels": meta.get("levels", []),
        "counts": {"episodes": k, "segments": k, "steps": int(k * t)},
        "imported_from": {"path": str(path.resolve()), "source_dataset": meta.get("source_dataset")},
        "created_at": utcnow().isoformat(), "generator": "paws import",
    }
    stage = new_stage_dir()
    try:
        save_npz(stage / "rollouts.npz", rollouts)
        save_npz(stage / "segments.npz", {"episode": np.arange(k, dtype=np.int64),
                                          "start": np.zeros(k, dtype=np.int64)})
        write_metadata(stage, ds_meta)
        ds = register_staged(s, stage, ds_meta, source="imported")
    finally:
        shutil.rmtree(stage, ignore_errors=True)
    try:
        _import_labels(s, ds, table, {b["name"]: b for b in meta.get("batches", [])})
        s.commit()
    except BaseException:
        s.rollback()
        raise
    return ds


def _import_labels(s: Session, ds: Dataset, table: list[dict[str, str]],
                   batch_info: dict[str, dict]) -> None:
    batches: dict[str, list[dict[str, str]]] = {}
    for row in table:
        batches.setdefault(row["batch"], []).append(row)
    for batch_name, rows in batches.items():
        pairs: dict[int, tuple[int, int]] = {}
        for r in rows:
            pairs.setdefault(int(r["pair"]), (int(r["seg_1"]), int(r["seg_2"])))
        order = sorted(pairs)
        info = batch_info.get(batch_name, {})
        batch = store.create_batch(s, dataset_id=row_id(ds), pairs=[pairs[p] for p in order],
                                   scheme=info.get("scheme", "uniform"), seed=info.get("seed", 0),
                                   name=batch_name, labels_per_pair=info.get("labels_per_pair", 1))
        comp_id = {p: row_id(c) for p, c in zip(order, store.comparisons(s, row_id(batch)))}
        for r in rows:
            who = store.get_or_create_labeller(s, r["labeller"], r["labeller_kind"])
            store.write_labels(s, labeller_id=row_id(who), labels=[store.LabelIn(
                comparison_id=comp_id[int(r["pair"])], choice=r["choice"],
                shown_at=datetime.fromisoformat(r["shown_at"]) if r["shown_at"] else None,
                answered_at=datetime.fromisoformat(r["answered_at"]),
                response_ms=float(r["response_ms"]) if r["response_ms"] else None)])
