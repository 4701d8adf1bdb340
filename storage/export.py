"""Exports of a labelled dataset from the store, and import of a `paws` export into another data
folder. The formats themselves, their versions and the numpy-only reader `load_export` are in
`storage.export_format`.

An imported dataset keeps its segments as episodes of length T (segment k = episode k, start 0),
so exporting it again gives the same arrays and the same label table; its env spec (the horizon
of the source's episodes too) is the source's. An import is checked whole
before anything is written, and registers its dataset, batches and labels in one transaction.
"""

from __future__ import annotations

import csv
import hashlib
import os
import shutil
import tempfile
import uuid
from datetime import datetime
from importlib import metadata
from pathlib import Path
from typing import Any, Optional

import numpy as np
from sqlmodel import Session

from storage import labels as store
from storage.arrays import CorruptDataError, load_npz, save_npz
from storage.datasets import (
    FORMAT_VERSION,
    LABEL_CONVENTION,
    LEVELS_DIR,
    ROLLOUT_EPISODE_KEYS,
    ROLLOUT_STEP_KEYS,
    TASK_STATEMENTS,
    content_digest,
    dataset_folder,
    get_dataset,
    load_metadata,
    new_stage_dir,
    register_staged,
    segment_arrays,
    write_metadata,
)
from storage.errors import InputError
from storage.export_format import (  # noqa: F401  (load_export and LoadedExport: the public reader, here too)
    CPL_ACTION_LIMIT,
    EXPORT_FORMAT_VERSION,
    EXPORT_KIND,
    LABEL_COLUMNS,
    LoadedExport,
    check_digests,
    check_label_table,
    check_segments,
    export_digests,
    label_summary,
    load_export,
    read_label_table,
    read_metadata,
    upgrade_metadata,
    write_card_and_schemas,
)
from storage.models import Dataset, row_id, utcnow
from storage.quality import AGGREGATION_RULE, aggregate, gold_accuracy

FORMATS = ("paws", "cpl")
DISTRIBUTION = "paws-studio"


def export_target(s: Session, *, dataset_id: int, out: Path, batch_id: Optional[int]) -> tuple[Path, Dataset]:
    """An export's checks before anything is written: `out` is a new path, the dataset exists and
    the batch (if any) is one of its own. Returns the path and the dataset."""
    out = Path(out)
    if out.exists():
        raise FileExistsError(f"export path {out} already exists; choose a new path")
    ds = get_dataset(s, dataset_id)
    if batch_id is not None:
        batch = store.get_batch(s, batch_id)
        if batch.dataset_id != dataset_id:
            raise InputError(f"batch {batch_id} belongs to dataset {batch.dataset_id}, not {dataset_id}")
    return out, ds


def export(s: Session, *, dataset_id: int, out: Path, fmt: str, batch_id: Optional[int] = None,
           command: Optional[str] = None, code_version: Optional[str] = None) -> Path:
    """Write the dataset's labelled comparisons (all, or one batch's) to `out`, a new path.

    `command` is recorded in a `paws` export's metadata and card as the command that made it,
    `code_version` (default: the installed package's version) as the code that wrote it."""
    if fmt not in FORMATS:
        raise InputError(f"unknown export format {fmt!r}; expected one of {', '.join(FORMATS)}")
    out, ds = export_target(s, dataset_id=dataset_id, out=out, batch_id=batch_id)
    rows = store.label_rows(s, dataset_id=dataset_id, batch_id=batch_id)
    if fmt == "cpl":
        _export_cpl(ds, rows, out)
    else:
        batches = [store.get_batch(s, b) for b in sorted({r.batch_id for r in rows})]
        info = [{"name": b.name, "scheme": b.scheme, "seed": b.seed, "n_pairs": b.n_pairs,
                 "labels_per_pair": b.labels_per_pair,
                 **({} if b.selection is None else {"selection": b.selection})} for b in batches]
        command = command or f"storage.export.export(dataset_id={dataset_id}, fmt='paws', batch_id={batch_id})"
        _export_paws(ds, rows, out, batch_id, info, command, code_version or package_version())
    return out


def export_download(s: Session, *, batch_id: int, fmt: str) -> Path:
    """A batch's export as one file (`paws`: the folder zipped) in a fresh temporary folder, the
    file's parent, which the caller removes once it is sent; removed here if the export fails."""
    batch = store.get_batch(s, batch_id)
    tmp = Path(tempfile.mkdtemp(prefix="paws-export-"))
    try:
        out = export(s, dataset_id=batch.dataset_id, out=tmp / f"batch{batch_id}", fmt=fmt, batch_id=batch_id,
                     command=f"GET /api/batches/{batch_id}/export?format={fmt}")
        if fmt == "paws":
            zipped = Path(shutil.make_archive(str(out), "zip", root_dir=out))
            shutil.rmtree(out)
            return zipped
        return out
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _export_cpl(ds: Dataset, rows: list[store.LabelRow], out: Path) -> None:
    """CPL's preference layout: the two segments of every answered pair side by side, float32."""
    prefs = store.preference_arrays(rows)
    if len(prefs["label"]) == 0:
        raise InputError(f"dataset {ds.id} has no labels to export")
    used = np.unique(np.concatenate([prefs["seg_1"], prefs["seg_2"]]))
    segs = segment_arrays(ds, ("obs", "action", "reward"), indices=used)
    where = {int(k): i for i, k in enumerate(used)}
    i1 = np.array([where[int(k)] for k in prefs["seg_1"]])
    i2 = np.array([where[int(k)] for k in prefs["seg_2"]])
    obs = segs["obs"].astype(np.float32)  # (K_used, T, D_obs)
    # CPL's loader clips actions to inside (-1, 1) itself; exported so, its clip changes nothing.
    action = np.clip(segs["action"].astype(np.float32), -CPL_ACTION_LIMIT, CPL_ACTION_LIMIT)  # (K_used, T, D_act)
    reward = segs["reward"].astype(np.float32)  # (K_used, T)
    out.parent.mkdir(parents=True, exist_ok=True)
    save_npz(out, {  # each (N, T, ...), label (N,)
        "obs_1": obs[i1], "action_1": action[i1], "reward_1": reward[i1],
        "obs_2": obs[i2], "action_2": action[i2], "reward_2": reward[i2],
        "label": prefs["label"].astype(np.float32),
        "format_version": np.array(EXPORT_FORMAT_VERSION, dtype=np.int64),
    })
    # np.savez appends .npz when missing; keep the path the caller asked for.
    if not out.exists() and out.with_name(out.name + ".npz").exists():
        os.replace(out.with_name(out.name + ".npz"), out)


def package_version() -> str:
    """`paws-studio <version>` of the installed distribution (`paws-studio unknown` without one)."""
    try:
        return f"{DISTRIBUTION} {metadata.version(DISTRIBUTION)}"
    except metadata.PackageNotFoundError:
        return f"{DISTRIBUTION} unknown"


def portable_level(level: dict[str, Any], folder: Path) -> dict[str, Any]:
    """A level's metadata with no path of the machine that made it: a checkpoint inside the dataset
    folder named relative to it, any other by the sha256 of its content (by its file name alone
    when the file is gone)."""
    out = dict(level)
    for key, holder in (("checkpoint_source", out), ("checkpoint", out.get("behaviour"))):
        if not isinstance(holder, dict) or not isinstance(holder.get(key), str) or not Path(holder[key]).is_absolute():
            continue
        if holder is not out:
            holder = out["behaviour"] = dict(holder)
        path = Path(holder[key])
        if path.is_relative_to(folder):
            holder[key] = str(path.relative_to(folder))
        elif path.is_file():
            holder[key] = f"sha256:{hashlib.sha256(path.read_bytes()).hexdigest()}"
        else:
            holder[key] = path.name
    return out


def _export_paws(ds: Dataset, rows: list[store.LabelRow], out: Path, batch_id: Optional[int],
                 batches: list[dict], command: str, code_version: str) -> None:
    meta = load_metadata(ds)
    segs = segment_arrays(ds, ROLLOUT_STEP_KEYS)
    # (episode, start) point into this store's rollouts; an export stands on its own without them.
    del segs["episode"], segs["start"]
    tmp = out.parent / f".{out.name}.part-{uuid.uuid4().hex[:6]}"
    tmp.mkdir(parents=True)
    try:
        save_npz(tmp / "segments.npz", segs)
        if (dataset_folder(ds) / LEVELS_DIR).is_dir():  # the levels' checkpoints: the expert oracle travels
            shutil.copytree(dataset_folder(ds) / LEVELS_DIR, tmp / LEVELS_DIR)
        _write_label_table(tmp / "labels.csv", rows)
        summary = label_summary(read_label_table(tmp / "labels.csv"))
        summary["aggregation"] = _write_aggregated(tmp / AGGREGATED_FILE, rows)
        measured = gold_accuracy(rows)
        for entry in summary["labellers"]:
            entry["gold_accuracy"] = measured.get(entry["name"])
        export_meta: dict[str, Any] = {
            "format_version": EXPORT_FORMAT_VERSION, "kind": EXPORT_KIND, "task": ds.task,
            "statement": TASK_STATEMENTS.get(ds.task), "segment_len": ds.segment_len,
            "env_spec": meta["env_spec"], "fps": meta["fps"], "label_convention": LABEL_CONVENTION,
            "levels": [portable_level(lvl, dataset_folder(ds)) for lvl in meta.get("levels", [])],
            "counts": {"segments": ds.n_segments, "labels": len(rows), "pairs": summary.pop("pairs")},
            "batches": batches, **summary,
            # the source's `paws dataset show` digest and code revision, and this export's own digests
            "source_dataset": {"name": ds.name, "id": ds.id, "batch_id": batch_id,
                               "content_digest": content_digest(ds), "git_revision": meta.get("git_revision")},
            "digests": export_digests(tmp, segs), "code_version": code_version,
            "exported_at": utcnow().isoformat(), "command": command, "seed": ds.seed,
        }
        write_metadata(tmp, export_meta)
        write_card_and_schemas(tmp, export_meta)
        os.replace(tmp, out)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _fmt_time(t: Optional[datetime]) -> str:
    return t.isoformat() if t else ""


AGGREGATED_FILE = "labels_aggregated.csv"
AGGREGATED_COLUMNS = ("pair", "batch", "seg_1", "seg_2", "votes_left", "votes_right", "votes_equal", "votes_skip",
                      "choice", "label")


def _write_aggregated(path: Path, rows: list[store.LabelRow]) -> dict[str, Any]:
    """Where pairs have several labels: one row per pair with its answers counted and the
    aggregated choice (`storage.quality.AGGREGATION_RULE`); returns the metadata saying how."""
    pairs = aggregate(rows)
    several = sum(sum(p["votes"].values()) > 1 for p in pairs)
    if several:
        with open(path, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(AGGREGATED_COLUMNS)
            for i, p in enumerate(pairs):  # the pair numbers of labels.csv (first appearance)
                v = p["votes"]
                w.writerow([i, p["batch"], p["seg_1"], p["seg_2"], v["left"], v["right"], v["equal"], v["skip"],
                            p["choice"], "" if p["label"] is None else p["label"]])
    return {"rule": AGGREGATION_RULE, "pairs_with_several_labels": several,
            "file": AGGREGATED_FILE if several else None}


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


def import_export(s: Session, path: Path) -> Dataset:
    """Bring a `paws` export (this format version or an older one) into this data folder as a new
    dataset with its batches and labels. Everything is checked before anything is written."""
    path = Path(path)
    if not path.is_dir():
        raise CorruptDataError(f"{path} is not a paws export folder")
    raw = read_metadata(path)
    table = read_label_table(path / "labels.csv")
    meta = upgrade_metadata(raw, table)
    segs = load_npz(path / "segments.npz")
    k, t = check_segments(segs, meta, f"{path}/segments.npz")
    check_label_table(table, k, f"{path}/labels.csv")
    checked = check_digests(path, meta, segs)
    batch_info = {b["name"]: b for b in meta.get("batches", [])}
    unknown = sorted({r["batch"] for r in table} - set(batch_info))
    if unknown:
        raise CorruptDataError(f"{path}/labels.csv names batches {unknown} that metadata.json does not list")

    name = f"{meta['task']}__import__{utcnow():%Y%m%d-%H%M%S}-{uuid.uuid4().hex[:6]}"
    # Its episodes are its segments (T steps each, `counts`), but the env spec stays the source's:
    # the horizon is the length of the source's episodes, which the card and `paws dataset show` report.
    spec = dict(meta["env_spec"])
    rollouts = {key: segs[key] for key in ROLLOUT_STEP_KEYS + ROLLOUT_EPISODE_KEYS}
    ds_meta = {
        "format_version": FORMAT_VERSION, "name": name, "task": meta["task"], "env_spec": spec,
        "segment_len": t, "fps": meta["fps"], "seed": meta.get("seed", 0),
        "label_convention": LABEL_CONVENTION, "levels": meta.get("levels", []),
        "counts": {"episodes": k, "segments": k, "steps": int(k * t)},
        "imported_from": {"path": str(path.resolve()), "source_dataset": meta.get("source_dataset"),
                          "format_version": raw.get("format_version"), "digests": meta.get("digests"),
                          "digests_checked": checked, "code_version": meta.get("code_version")},
        "created_at": utcnow().isoformat(), "generator": "paws import",
    }
    stage = new_stage_dir()
    try:
        save_npz(stage / "rollouts.npz", rollouts)
        save_npz(stage / "segments.npz", {"episode": np.arange(k, dtype=np.int64),
                                          "start": np.zeros(k, dtype=np.int64)})
        write_metadata(stage, ds_meta)
        if (path / LEVELS_DIR).is_dir():
            shutil.copytree(path / LEVELS_DIR, stage / LEVELS_DIR)
        return register_staged(s, stage, ds_meta, source="imported",
                               fill=lambda ds: _import_labels(s, ds, table, batch_info))
    finally:
        shutil.rmtree(stage, ignore_errors=True)


def import_digests(row: Dataset) -> str:
    """One line on an imported dataset's digests: its own (`paws dataset show`'s) and its source's
    as the export recorded it, which differ because an import holds the source's segments only,
    not its whole episodes; and whether the export's content matched its own digests."""
    came = load_metadata(row).get("imported_from") or {}
    source = (came.get("source_dataset") or {}).get("content_digest")
    checked = ("the export's content matched its digests" if came.get("digests_checked")
               else "the export records no digests (made before they were), so its content was not checked")
    return (f"content digest {content_digest(row)} (this dataset); source dataset's "
            f"{source or 'not recorded'} (its `paws dataset show`; an import holds its segments only, "
            f"so the two differ); {checked}")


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
        info = batch_info[batch_name]
        batch = store.create_batch(s, dataset_id=row_id(ds), pairs=[pairs[p] for p in order],
                                   scheme=info["scheme"], seed=info["seed"], name=batch_name,
                                   labels_per_pair=info["labels_per_pair"], selection=info.get("selection"))
        comp_id = {p: row_id(c) for p, c in zip(order, store.comparisons(s, row_id(batch)))}
        for r in rows:
            who = store.get_or_create_labeller(s, r["labeller"], r["labeller_kind"])
            store.write_labels(s, labeller_id=row_id(who), labels=[store.LabelIn(
                comparison_id=comp_id[int(r["pair"])], choice=r["choice"],
                shown_at=datetime.fromisoformat(r["shown_at"]) if r["shown_at"] else None,
                answered_at=datetime.fromisoformat(r["answered_at"]),
                response_ms=float(r["response_ms"]) if r["response_ms"] else None)])
