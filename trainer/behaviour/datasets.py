"""`paws dataset create`: behaviour rollouts -> segments -> a registered, self-describing dataset."""

from __future__ import annotations

import shutil
import uuid
from collections.abc import Callable
from dataclasses import replace
from datetime import UTC, datetime
from pathlib import Path
from typing import Optional

from storage import db
from storage.arrays import save_npz
from storage.datasets import (
    FORMAT_VERSION,
    LABEL_CONVENTION,
    LEVELS_DIR,
    new_stage_dir,
    register_staged,
    write_metadata,
)
from storage.models import Dataset
from trainer import seeds
from trainer.behaviour import calibrate
from trainer.behaviour.levels import MANIFEST, SHIPPED_DIR, level_checkpoints
from trainer.behaviour.policies import BehaviourSpec
from trainer.behaviour.rollouts import collect, episode_summary, process_env
from trainer.behaviour.segments import DEFAULT_SEGMENT_LEN, sample_segments
from trainer.provenance import git_revision
from trainer.sim.envs import DEFAULT_HORIZON, METAWORLD_TASKS, check_task, env_spec

BEHAVIOURS = ("auto", "checkpoints", "scripted")


def shipped_manifest(task: str) -> Optional[Path]:
    path = SHIPPED_DIR / task / MANIFEST
    return path if path.is_file() else None


def resolve_levels(task: str, horizon: int, checkpoints: Optional[list[str]], behaviour: str = "auto",
                   progress: Optional[Callable[[int], None]] = None) -> tuple[list[BehaviourSpec], str]:
    """Behaviour levels, worst first: the given SAC checkpoints; else `checkpoints`, the four
    checkpoints of one SAC run shipped for the task (the paper's kind of data); else `scripted`,
    the calibrated degraded scripted expert (a quick stand-in). `auto` takes shipped checkpoints
    where the task has them and the scripted levels elsewhere."""
    if behaviour not in BEHAVIOURS:
        raise ValueError(f"unknown behaviour {behaviour!r}; known: {', '.join(BEHAVIOURS)}")
    if checkpoints:
        return [BehaviourSpec("sac", checkpoint=c) for c in checkpoints], "sac checkpoints"
    manifest = shipped_manifest(task)
    if behaviour == "checkpoints" or (behaviour == "auto" and manifest is not None):
        if manifest is None:
            raise ValueError(f"{task} has no shipped behaviour checkpoints: make them with "
                             f"`paws behaviour train --task {task} --ship`, or use --behaviour scripted")
        return ([BehaviourSpec("sac", checkpoint=c) for c in level_checkpoints(manifest)],
                f"shipped SAC checkpoints (trainer/behaviour/checkpoints/{task})")
    if task not in METAWORLD_TASKS:
        raise ValueError(
            f"{task} has no scripted expert: pass SAC checkpoints (train them with `paws behaviour train`)"
        )
    levels = calibrate.levels_for(task, horizon)
    if levels is not None:
        return levels, "shipped calibration (trainer/behaviour/calibration.json)"
    entry = calibrate.calibrate(task, horizon=horizon, progress=progress)
    return [BehaviourSpec("scripted", p, entry["noise"]) for p in entry["p_random"]], "calibrated now"


def create_dataset(task: str, episodes_per_level: int, segments: int, seed: int,
                   segment_len: int = DEFAULT_SEGMENT_LEN, horizon: int = DEFAULT_HORIZON,
                   checkpoints: Optional[list[str]] = None, workers: Optional[int] = None,
                   progress: Optional[Callable[[int], None]] = None, behaviour: str = "auto") -> Dataset:
    check_task(task)
    if episodes_per_level < 1:
        raise ValueError(f"episodes per level must be >= 1, got {episodes_per_level}")
    if segments < 1:
        raise ValueError(f"number of segments must be >= 1, got {segments}")
    if not 1 <= segment_len <= horizon:
        raise ValueError(f"segment length must be in [1, horizon={horizon}], got {segment_len}")
    levels, levels_source = resolve_levels(task, horizon, checkpoints, behaviour)
    stage = new_stage_dir()
    try:
        held = hold_checkpoints(levels, stage)
        rollouts = collect(task, horizon, [spec for spec, _ in held], episodes_per_level, seed, workers=workers,
                           progress=progress)
        summary = episode_summary(rollouts)
        segs = sample_segments(len(rollouts["level"]), horizon, segment_len, segments,
                               seeds.rng(seed, seeds.SEGMENT_SAMPLING))

        created = datetime.now(UTC)
        name = f"{task}__s{seed}__{created:%Y%m%d-%H%M%S}-{uuid.uuid4().hex[:6]}"
        spec = env_spec(task, horizon, env=process_env(task, horizon))  # the env collect() rolled out in
        metadata = {
            "format_version": FORMAT_VERSION,
            "name": name,
            "task": task,
            "env_spec": spec,
            "segment_len": segment_len,
            "fps": spec["control_hz"],
            "seed": seed,
            "label_convention": LABEL_CONVENTION,
            "levels_source": levels_source,
            "levels": [
                {
                    "level": i,
                    "behaviour": recorded.to_dict(),
                    **({"checkpoint_source": original.checkpoint} if original.checkpoint else {}),
                    "episodes": int((rollouts["level"] == i).sum()),
                    "success_rate": float(summary["success"][rollouts["level"] == i].mean()),
                    "mean_return": float(summary["return"][rollouts["level"] == i].mean()),
                }
                for i, (original, (_, recorded)) in enumerate(zip(levels, held))
            ],
            "counts": {"episodes": int(len(rollouts["level"])), "segments": segments,
                       "steps": int(rollouts["reward"].size)},
            "arrays": {k: {"shape": list(v.shape), "dtype": str(v.dtype)} for k, v in rollouts.items()},
            "created_at": created.isoformat(),
            "git_revision": git_revision(),
            "generator": "paws dataset create",
        }
        save_npz(stage / "rollouts.npz", rollouts)
        save_npz(stage / "segments.npz", segs)
        write_metadata(stage, metadata)
        with db.session() as s:
            return register_staged(s, stage, metadata, source="generated")
    finally:
        shutil.rmtree(stage, ignore_errors=True)


def hold_checkpoints(levels: list[BehaviourSpec], folder: Path) -> list[tuple[BehaviourSpec, BehaviourSpec]]:
    """Copy each SAC level's actor (.pt and its .json) into the dataset folder's `levels/`, so the
    dataset holds the policies it was rolled out with and its expert oracle, whatever later
    happens to the files it came from. Per level: the spec that reads the copy (to roll out) and
    the one the metadata records (the copy's path relative to the dataset folder)."""
    out = []
    for i, spec in enumerate(levels):
        if spec.kind != "sac" or not spec.checkpoint:
            out.append((spec, spec))
            continue
        src = Path(spec.checkpoint).with_suffix(".pt")
        rel = Path(LEVELS_DIR) / f"L{i}_{src.name}"
        (folder / LEVELS_DIR).mkdir(exist_ok=True)
        for f, suffix in ((src, ".pt"), (src.with_suffix(".json"), ".json")):
            shutil.copyfile(f, folder / rel.with_suffix(suffix))
        out.append((replace(spec, checkpoint=str(folder / rel)), replace(spec, checkpoint=rel.as_posix())))
    return out
