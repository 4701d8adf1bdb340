"""The export formats on disk, and reading them with numpy alone (no SQLite, no simulator).

- `paws` (a folder): `metadata.json` (described by `schema/metadata.schema.json`), `segments.npz`
  (every segment of the dataset: per step (K, T, ...) obs, obs_full, action, reward, success, qpos,
  qvel, mocap_pos, mocap_quat; per segment layout, episode_seed, level), `labels.csv` (one row per
  label, described by `schema/labels.schema.json`), `levels/` where the levels are SAC checkpoints
  (their actors, which the metadata names relative to the folder) and `README.md`, the dataset
  card written from the metadata. `load_export(folder)` reads it.
- `cpl` (one .npz, the layout CPL's preference loader reads): obs_1, action_1, reward_1, obs_2,
  action_2, reward_2 shaped (N, T, ...), label (N,) = P(segment 2 preferred) with 0.5 for equal,
  all float32, actions inside (-1, 1); skips left out; plus `format_version`.

Format versions (`FORMAT_HISTORY`): 1 had no card, no schemas, no labeller summary and no command
in its metadata, and a cpl file without rewards or version; `upgrade_metadata` brings version 1
metadata to the current version, and a newer or unknown version is refused by name.
"""

from __future__ import annotations

import csv
import hashlib
import math
import shutil
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np

from storage.arrays import (
    ROLLOUT_EPISODE_KEYS,
    ROLLOUT_STEP_KEYS,
    CorruptDataError,
    arrays_digest,
    check_shapes,
    load_npz,
    read_metadata,
)

EXPORT_FORMAT_VERSION = 2
FORMAT_HISTORY = {
    1: "metadata.json, segments.npz, labels.csv; cpl: obs, action and label only",
    2: "adds README.md (the dataset card), schema/, the task statement, labellers, label distribution "
       "and the command to metadata.json; cpl: reward_1/reward_2, float32 throughout, actions inside "
       "(-1, 1), format_version",
}
EXPORT_KIND = "paws-export"
LABEL_COLUMNS = ("pair", "batch", "seg_1", "seg_2", "labeller", "labeller_kind", "choice", "label",
                 "shown_at", "answered_at", "response_ms")
# The store's pair vocabulary (storage.labels.CHOICES and choice_to_label; a test checks they agree),
# kept here so that reading an export needs nothing but numpy.
CHOICES = ("left", "right", "equal", "skip")
LABEL_OF_CHOICE = {"left": 0.0, "right": 1.0, "equal": 0.5}
LABELLER_KINDS = ("human", "oracle")
SCHEME_TEXT = {
    "sparse": "2n distinct segments, the first half compared with the second, each segment used once",
    "uniform": "independent pairs of two different segments, drawn with replacement across pairs",
    "disagreement": "chosen from earlier labels: the fresh pairs on which an ensemble of advantage models "
                    "disagreed most (variance of their preference probabilities)",
    "entropy": "chosen from earlier labels: the fresh pairs whose mean preference probability under an "
               "ensemble of advantage models was most uncertain (entropy)",
}
CPL_KEYS = ("obs_1", "action_1", "reward_1", "obs_2", "action_2", "reward_2", "label")
CPL_ACTION_LIMIT = 1.0 - 1e-5
"""Exported actions are clipped to this magnitude: inside (-1, 1), as CPL's loader wants them."""
SCHEMA_DIR = Path(__file__).parent / "schemas"
SCHEMA_FILES = ("metadata.schema.json", "labels.schema.json")


# --- metadata ----------------------------------------------------------------------------------

def label_summary(table: list[dict[str, str]]) -> dict[str, Any]:
    """Labellers with their counts, labellers by kind, the label distribution and the pair count."""
    dist = {c: 0 for c in CHOICES}
    who: dict[str, dict[str, Any]] = {}
    for r in table:
        dist[r["choice"]] += 1
        entry = who.setdefault(r["labeller"], {"name": r["labeller"], "kind": r["labeller_kind"],
                                               "labels": 0, "skips": 0, "gold_accuracy": None})
        entry["labels"] += 1
        entry["skips"] += r["choice"] == "skip"
    kinds: dict[str, dict[str, int]] = {}
    for entry in who.values():
        k = kinds.setdefault(entry["kind"], {"labellers": 0, "labels": 0})
        k["labellers"] += 1
        k["labels"] += entry["labels"]
    return {"labellers": sorted(who.values(), key=lambda e: (e["kind"], e["name"])),
            "labeller_kinds": dict(sorted(kinds.items())), "label_distribution": dist,
            "pairs": len({(r["batch"], r["pair"]) for r in table})}


def upgrade_metadata(meta: dict[str, Any], table: list[dict[str, str]]) -> dict[str, Any]:
    """An export's metadata in the current format version; refuses what it cannot read by name."""
    if meta.get("kind") != EXPORT_KIND:
        raise CorruptDataError(f"metadata kind {meta.get('kind')!r} is not {EXPORT_KIND!r}: not a paws export")
    version = meta.get("format_version")
    if version == EXPORT_FORMAT_VERSION:
        return meta
    if isinstance(version, int) and not isinstance(version, bool) and version > EXPORT_FORMAT_VERSION:
        raise CorruptDataError(f"export format version {version} is newer than this PAWS Studio reads "
                               f"(up to {EXPORT_FORMAT_VERSION}); update PAWS Studio to import it")
    if version != 1:
        raise CorruptDataError(f"unknown export format version {version!r}; this PAWS Studio reads "
                               f"versions {', '.join(map(str, sorted(FORMAT_HISTORY)))}")
    summary = label_summary(table)
    counts = dict(meta["counts"], pairs=summary.pop("pairs"))
    return dict(meta, **summary, counts=counts, format_version=EXPORT_FORMAT_VERSION, statement=None,
                command=None, upgraded_from=1)


# --- labels.csv --------------------------------------------------------------------------------

def read_label_table(path: Path) -> list[dict[str, str]]:
    if not Path(path).is_file():
        raise CorruptDataError(f"missing label table {path}")
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        if tuple(reader.fieldnames or ()) != LABEL_COLUMNS:
            raise CorruptDataError(f"{path}: columns {reader.fieldnames}, expected {list(LABEL_COLUMNS)}")
        return list(reader)


def _int(value: str, what: str) -> int:
    try:
        return int(value)
    except ValueError:
        raise CorruptDataError(f"{what} {value!r} is not an integer") from None


def _time(value: str, what: str) -> datetime:
    try:
        return datetime.fromisoformat(value)
    except ValueError:
        raise CorruptDataError(f"{what} {value!r} is not an ISO 8601 time") from None


def check_label_table(table: list[dict[str, str]], n_segments: int, where: str = "labels.csv") -> None:
    """Every row well formed, its segments among the export's `n_segments`, one pair one comparison,
    one answer per labeller and pair. The error names the line (the header is line 1) and the value."""
    pair_of: dict[tuple[str, int], tuple[int, int]] = {}
    answered: set[tuple[str, int, str]] = set()
    for line, r in enumerate(table, start=2):
        at = f"{where} line {line}:"
        pair = _int(r["pair"], f"{at} pair")
        segs = (_int(r["seg_1"], f"{at} seg_1"), _int(r["seg_2"], f"{at} seg_2"))
        for name, seg in zip(("seg_1", "seg_2"), segs):
            if not 0 <= seg < n_segments:
                raise CorruptDataError(f"{at} {name} {seg} is outside the export's {n_segments} segments "
                                       f"(0 to {n_segments - 1})")
        if pair < 0 or not r["batch"] or not r["labeller"]:
            raise CorruptDataError(f"{at} pair {r['pair']!r}, batch {r['batch']!r} and labeller "
                                   f"{r['labeller']!r} must be a pair index >= 0 and two names")
        if r["labeller_kind"] not in LABELLER_KINDS:
            raise CorruptDataError(f"{at} unknown labeller_kind {r['labeller_kind']!r}; expected one of "
                                   f"{', '.join(LABELLER_KINDS)}")
        if r["choice"] not in CHOICES:
            raise CorruptDataError(f"{at} unknown choice {r['choice']!r}; expected one of {', '.join(CHOICES)}")
        expected = LABEL_OF_CHOICE.get(r["choice"])
        if (r["label"] != "") if expected is None else (r["label"] == "" or float(r["label"]) != expected):
            raise CorruptDataError(f"{at} label {r['label']!r} does not match choice {r['choice']!r} "
                                   f"(expected {'' if expected is None else expected!r})")
        if pair_of.setdefault((r["batch"], pair), segs) != segs:
            raise CorruptDataError(f"{at} pair {pair} of batch {r['batch']!r} is segments {segs} here and "
                                   f"{pair_of[(r['batch'], pair)]} above")
        if (r["batch"], pair, r["labeller"]) in answered:
            raise CorruptDataError(f"{at} labeller {r['labeller']!r} answers pair {pair} twice")
        answered.add((r["batch"], pair, r["labeller"]))
        _time(r["answered_at"], f"{at} answered_at")
        if r["shown_at"]:
            _time(r["shown_at"], f"{at} shown_at")
        if r["response_ms"] and not (math.isfinite(ms := float(r["response_ms"])) and ms >= 0):
            raise CorruptDataError(f"{at} response_ms {r['response_ms']!r} must be a finite number >= 0")


def check_segments(segs: dict[str, np.ndarray], meta: dict[str, Any], where: str) -> tuple[int, int]:
    k, t = check_shapes(segs, step_keys=ROLLOUT_STEP_KEYS, item_keys=ROLLOUT_EPISODE_KEYS, what=where)
    if k != meta["counts"]["segments"] or t != meta["segment_len"]:
        raise CorruptDataError(f"{where}: segments are ({k}, {t}), metadata says "
                               f"({meta['counts']['segments']}, {meta['segment_len']})")
    return k, t


# What `digests` in metadata.json covers: the file each digest is of.
DIGEST_FILES = {"segments": "segments.npz", "labels": "labels.csv"}


def export_digests(folder: Path, segs: dict[str, np.ndarray]) -> dict[str, str]:
    """The digests a `paws` export records of its own content: sha256 over its segments' arrays
    (`storage.arrays.arrays_digest`: the arrays, not the file's bytes) and over labels.csv."""
    return {"segments": arrays_digest({"segments": segs}),
            "labels": hashlib.sha256((Path(folder) / DIGEST_FILES["labels"]).read_bytes()).hexdigest()}


def check_digests(folder: Path, meta: dict[str, Any], segs: dict[str, np.ndarray]) -> bool:
    """Whether the export's content was checked against the digests its metadata records (False:
    an export made before exports had them); CorruptDataError where one differs."""
    recorded = meta.get("digests")
    if not recorded:
        return False
    found = export_digests(folder, segs)
    for key, file in DIGEST_FILES.items():
        if recorded.get(key) != found[key]:
            raise CorruptDataError(f"{folder}/{file}: content digest {found[key]} differs from the "
                                   f"{recorded.get(key)!r} metadata.json records: the export was changed "
                                   "or damaged after it was written")
    return True


# --- reading -----------------------------------------------------------------------------------

@dataclass
class LoadedExport:
    metadata: dict[str, Any]
    """metadata.json, in the current format version."""
    segments: dict[str, np.ndarray]
    """Every segment: per step (K, T, ...) obs, obs_full, action, reward, success, qpos, qvel,
    mocap_pos, mocap_quat; per segment (K, ...) layout, episode_seed, level."""
    pairs: dict[str, np.ndarray]
    """One entry per answered label (skips left out), in labels.csv's order: seg_1, seg_2 (N,)
    int64 indices into the segments, label (N,) float32 = P(segment 2 preferred), pair (N,) int64,
    batch, labeller and labeller_kind (N,) str."""


def load_export(folder: Path | str) -> LoadedExport:
    """A `paws` export folder as numpy arrays, checked as `paws import` checks it."""
    folder = Path(folder)
    if not folder.is_dir():
        raise CorruptDataError(f"{folder} is not a paws export folder")
    table = read_label_table(folder / "labels.csv")
    meta = upgrade_metadata(read_metadata(folder), table)
    segs = load_npz(folder / "segments.npz")
    k, _ = check_segments(segs, meta, f"{folder}/segments.npz")
    check_label_table(table, k, f"{folder}/labels.csv")
    check_digests(folder, meta, segs)
    kept = [r for r in table if r["choice"] != "skip"]
    pairs: dict[str, np.ndarray] = {
        "seg_1": np.array([int(r["seg_1"]) for r in kept], dtype=np.int64),
        "seg_2": np.array([int(r["seg_2"]) for r in kept], dtype=np.int64),
        "label": np.array([float(r["label"]) for r in kept], dtype=np.float32),
        "pair": np.array([int(r["pair"]) for r in kept], dtype=np.int64),
    }
    for key in ("batch", "labeller", "labeller_kind"):
        pairs[key] = np.array([r[key] for r in kept], dtype=str)
    return LoadedExport(metadata=meta, segments=segs, pairs=pairs)


def load_cpl(path: Path | str) -> dict[str, np.ndarray]:
    """A `cpl` export: obs_1, action_1, obs_2, action_2 (N, T, ...) and label (N,), float32, with
    reward_1/reward_2 (N, T) when the file has them (version 1 files do not)."""
    z = load_npz(Path(path))
    version = int(z["format_version"]) if "format_version" in z else 1
    if version > EXPORT_FORMAT_VERSION:
        raise CorruptDataError(f"{path}: cpl format version {version} is newer than this PAWS Studio "
                               f"reads (up to {EXPORT_FORMAT_VERSION})")
    needed = [k for k in CPL_KEYS if version >= 2 or not k.startswith("reward")]
    missing = [k for k in needed if k not in z]
    if missing:
        raise CorruptDataError(f"{path}: a cpl file of format version {version} lacks {missing}")
    check_shapes(z, step_keys=tuple(k for k in needed if k != "label"), item_keys=("label",),
                        what=str(path))
    return {k: z[k].astype(np.float32) for k in needed}


# --- the dataset card --------------------------------------------------------------------------

def _behaviour_text(b: dict[str, Any]) -> str:
    parts = [str(b.get("kind", "?"))]
    for key, value in sorted(b.items()):
        if key == "kind" or value is None:
            continue
        parts.append(f"{key} {Path(value).name if key == 'checkpoint' else value}")
    return ", ".join(parts)


def _pct(n: int, total: int) -> str:
    return f"{100 * n / total:.0f} %" if total else "-"


def dataset_card(meta: dict[str, Any]) -> str:
    """The README.md of a `paws` export, written from its (current-version) metadata alone."""
    spec, counts = meta["env_spec"], meta["counts"]
    lines = [
        f"# {meta['task']}: {counts['labels']} preference labels over {counts['segments']} segments",
        "",
        f"A PAWS Studio dataset export, format version {meta['format_version']}"
        + (f" (upgraded from {meta['upgraded_from']})" if meta.get("upgraded_from") else "") + ", made by "
        + (f"`{meta['command']}`" if meta.get("command") else "an unrecorded command")
        + f" on {meta['exported_at'][:10]}.",
        "",
        f"**Task** `{meta['task']}` ({spec.get('suite', '?')}): {meta.get('statement') or 'no statement recorded'}. "
        f"Segments of {meta['segment_len']} steps ({meta['fps']:g} steps/s) from episodes of "
        f"{spec['horizon']} steps; observations {spec['obs_dim']}-d, actions {spec['action_dim']}-d.",
        "",
        "## Behaviour levels",
        "",
        "| level | behaviour | episodes | success | mean return |",
        "|---|---|---:|---:|---:|",
    ]
    lines += [f"| {lvl['level']} | {_behaviour_text(lvl['behaviour'])} | {lvl['episodes']} | "
              f"{100 * lvl['success_rate']:.0f} % | {lvl['mean_return']:.0f} |" for lvl in meta["levels"]]
    lines += ["", "## Pairs", ""]
    lines += [f"- batch `{b['name']}`: {b['n_pairs']} pairs, {b['scheme']} "
              f"({SCHEME_TEXT.get(b['scheme'], 'unknown scheme')}), seed {b['seed']}, "
              f"{b['labels_per_pair']} label(s) wanted per pair" for b in meta["batches"]]
    lines += ["", "## Labellers", "", "| labeller | kind | labels | skips | gold accuracy |", "|---|---|---:|---:|---:|"]
    lines += [f"| {e['name']} | {e['kind']} | {e['labels']} | {e['skips']} | "
              f"{'not measured' if e['gold_accuracy'] is None else format(e['gold_accuracy'], '.0%')} |"
              for e in meta["labellers"]]
    lines += ["", "By kind: " + "; ".join(f"{kind} {k['labellers']} labeller(s), {k['labels']} labels"
                                          for kind, k in meta["labeller_kinds"].items()) + "."]
    dist = meta["label_distribution"]
    total = sum(dist.values())
    lines += ["", "## Labels", "",
              ", ".join(f"{c} {dist[c]} ({_pct(dist[c], total)})" for c in CHOICES)
              + f" over {counts['pairs']} pairs. `label` = P(segment 2, the right clip, preferred): "
              "right 1.0, left 0.0, equal 0.5; a skip is not a label.",
              *_aggregation_lines(meta),
              "", "## Files", "",
              "- `metadata.json` (`schema/metadata.schema.json`): everything above, and the env spec.",
              "- `segments.npz`: every segment, per step (K, T, ...) " + ", ".join(ROLLOUT_STEP_KEYS)
              + "; per segment " + ", ".join(ROLLOUT_EPISODE_KEYS) + " (simulator state to re-render them).",
              "- `labels.csv` (`schema/labels.schema.json`): one row per label, " + ", ".join(LABEL_COLUMNS) + ".",
              *(["- `levels/`: the SAC behaviour levels' actor checkpoints (.pt weights, .json shapes), "
                 "named by `levels[].behaviour.checkpoint`; the best one is the expert oracle."]
                if _holds_levels(meta) else []),
              "", "Read it with numpy alone: `from storage.export_format import load_export; "
              "ex = load_export(folder)`.", ""]
    return "\n".join(lines)


def _holds_levels(meta: dict[str, Any]) -> bool:
    """Whether the levels' checkpoints lie in the folder (named relative to it)."""
    checkpoints = [(lvl.get("behaviour") or {}).get("checkpoint") for lvl in meta.get("levels", [])]
    return any(c and not Path(c).is_absolute() for c in checkpoints)


def _aggregation_lines(meta: dict[str, Any]) -> list[str]:
    agg = meta.get("aggregation") or {}
    if not agg.get("file"):
        return []
    return ["", f"{agg['pairs_with_several_labels']} pairs have several labels; `{agg['file']}` gives one row "
                f"per pair with its answers counted and one choice: {agg['rule']}."]


def write_card_and_schemas(folder: Path, meta: dict[str, Any]) -> None:
    (folder / "README.md").write_text(dataset_card(meta))
    (folder / "schema").mkdir(exist_ok=True)
    for name in SCHEMA_FILES:
        shutil.copyfile(SCHEMA_DIR / name, folder / "schema" / name)
