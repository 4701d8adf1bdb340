"""Behaviour levels from one SAC run: four checkpoints in the paper's success bands (Table 8).

`select_levels` reads a run's `checkpoints.json` (written by `trainer.behaviour.sac`) and picks,
worst first, one checkpoint per band: success <= 15 %, 30-50 %, 60-80 % and >= 90 %, at increasing
steps (each level comes later in training than the one before). L0-L2 take the earliest checkpoint
of their band after the level before, L3 the best one after L2 (success, then return). `write_manifest`
records them with the training command; `ship` copies the four actor files and the manifest into
`trainer/behaviour/checkpoints/<task>/`, the checkpoints this repository ships.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any, Optional

from trainer.behaviour.actor import write_json

BANDS: tuple[tuple[float, float], ...] = ((0.0, 0.15), (0.30, 0.50), (0.60, 0.80), (0.90, 1.0))
MIN_EVAL_EPISODES = 50
SHIPPED_DIR = Path(__file__).resolve().parent / "checkpoints"
MANIFEST = "manifest.json"


class LevelsNotFound(ValueError):
    """The run has no checkpoint in some band (yet): train longer or checkpoint more often."""


def _in_band(entry: dict[str, Any], band: tuple[float, float]) -> bool:
    lo, hi = band
    return lo - 1e-9 <= entry["success_rate"] <= hi + 1e-9


def select_levels(index: list[dict[str, Any]], min_episodes: int = MIN_EVAL_EPISODES,
                  bands: tuple[tuple[float, float], ...] = BANDS, min_step: int = 0) -> list[dict[str, Any]]:
    """Four checkpoint entries, worst first, one per band, at increasing steps.

    Only checkpoints after `min_step` count: `write_manifest` passes the run's `learning_starts`,
    since an actor saved before any learning is its random initialisation, not a stage of training.

    L1-L2: the earliest checkpoint of its band that comes after the level before (greedy, so the
    earliest such sequence; it leaves the most room for the later levels); L0: the latest
    checkpoint of the bottom band before L1, the most experienced of the poor policies (the paper's
    L0s have returns well above a random policy's, e.g. door-open 462 at 30k steps; an actor a few
    thousand steps in acts almost at random); L3: the best checkpoint in the top band after L2
    (highest success, then return, then the earliest)."""
    entries = sorted((e for e in index if "success_rate" in e and e.get("episodes", 0) >= min_episodes
                      and e["step"] > min_step), key=lambda e: e["step"])
    chosen: list[dict[str, Any]] = []
    for b, band in enumerate(bands):
        after = chosen[-1]["step"] if chosen else None
        candidates = [e for e in entries if (after is None or e["step"] > after) and _in_band(e, band)]
        if not candidates:
            raise LevelsNotFound(_missing(entries, bands, b, after))
        last = b == len(bands) - 1
        chosen.append(max(candidates, key=lambda e: (e["success_rate"], e["mean_return"], -e["step"]))
                      if last else candidates[0])
    # any bottom-band checkpoint before L1 leaves L1 (the earliest after it) and so the rest the same
    chosen[0] = [e for e in entries if e["step"] < chosen[1]["step"] and _in_band(e, bands[0])][-1]
    return chosen


def _missing(entries: list[dict[str, Any]], bands: tuple[tuple[float, float], ...], b: int,
             after: Optional[int] = None) -> str:
    lo, hi = bands[b]
    where = f" after step {after}" if after is not None else ""
    curve = ", ".join(f"{e['step']}:{e['success_rate']:.2f}" for e in entries[-12:])
    return (f"no checkpoint with success in [{lo:.2f}, {hi:.2f}]{where} among {len(entries)} evaluated "
            f"checkpoints (last: {curve or 'none'}); train longer or checkpoint more often")


def manifest_for(folder: Path, levels: list[dict[str, Any]], command: str) -> dict[str, Any]:
    cfg = json.loads((folder / "config.json").read_text())
    return {
        "format": "paws-behaviour-levels-1",
        "task": cfg["task"],
        "seed": cfg["seed"],
        "command": command,
        "config": cfg,
        "bands": [list(b) for b in BANDS],
        "levels": [{"level": i, "step": e["step"], "path": Path(e["path"]).name, "success_rate": e["success_rate"],
                    "mean_return": e["mean_return"], "eval_episodes": e["episodes"]} for i, e in enumerate(levels)],
    }


def write_manifest(folder: Path, command: str, min_episodes: int = MIN_EVAL_EPISODES) -> dict[str, Any]:
    """Select the levels of the run in `folder` and write `folder/manifest.json`."""
    folder = Path(folder)
    index = json.loads((folder / "checkpoints.json").read_text())
    min_step = int(json.loads((folder / "config.json").read_text()).get("learning_starts", 0))
    manifest = manifest_for(folder, select_levels(index, min_episodes, min_step=min_step), command)
    write_json(folder / MANIFEST, manifest)
    return manifest


def ship(folder: Path, dest: Optional[Path] = None) -> Path:
    """Copy the manifest's actor files (.pt + .json) and the manifest into `dest`
    (default trainer/behaviour/checkpoints/<task>/), replacing the actor files there; no training state travels."""
    folder = Path(folder)
    manifest = json.loads((folder / MANIFEST).read_text())
    dest = Path(dest) if dest else SHIPPED_DIR / manifest["task"]
    dest.mkdir(parents=True, exist_ok=True)
    for old in [*dest.glob("actor_*.pt"), *dest.glob("actor_*.json")]:  # an earlier selection's files
        old.unlink()
    for lvl in manifest["levels"]:
        src = folder / lvl["path"]
        for f in (src, src.with_suffix(".json")):
            shutil.copy2(f, dest / f.name)
    (dest / MANIFEST).write_text(json.dumps(manifest, indent=1))
    return dest


def level_checkpoints(manifest_path: Path) -> list[str]:
    """The four actor paths of a manifest, worst first (for `paws dataset create --checkpoint`)."""
    manifest_path = Path(manifest_path)
    manifest = json.loads(manifest_path.read_text())
    return [str(manifest_path.parent / lvl["path"]) for lvl in manifest["levels"]]
