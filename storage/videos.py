"""Policy videos: evaluation episodes of a finished run's policy, rendered by a trainer worker (its
`video` job, `trainer.service.videos`) with the labelling clips' off-screen renderer.

They live in the run's folder, `runs/<name>/videos/`: one `episode_<i>.mp4` per episode and
`videos.json`, the list `[{"episode", "success", "return", "file", "frames"}]`, written last, so a
listed video is complete; for a PAWS run also its per-segment weights (`WEIGHTS`). A run of a
comparison gets its videos queued when it succeeds (the train job's payload `videos`: how many
episodes); any succeeded run can have them queued by hand.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from sqlmodel import Session

from storage import jobs
from storage import runs as runstore
from storage.errors import InputError
from storage.models import Job, Run, row_id

FOLDER = "videos"
INDEX = "videos.json"
DEFAULT_EPISODES = 2
MAX_EPISODES = 10


# A PAWS run's per-segment weights (K,), mean 1 over D, as numpy (its checkpoint needs torch): the
# video job writes them beside the videos, for the dataset browser (`storage.browse`).
WEIGHTS = "segment_weights.npy"


class VideoNotFound(LookupError):
    pass


class NotFinished(InputError):
    """The run has no policy to film (it has not succeeded)."""


def video_folder(run: Run) -> Path:
    return runstore.run_folder(run) / FOLDER


def list_videos(run: Run) -> list[dict[str, Any]]:
    """The run's rendered episodes in order (empty until its video job has written them)."""
    index = video_folder(run) / INDEX
    if not index.is_file():
        return []
    return list(json.loads(index.read_text()))


def video_path(run: Run, episode: int) -> Path:
    """The file of one listed episode (VideoNotFound when there is none)."""
    for v in list_videos(run):
        if int(v["episode"]) == episode:
            path = video_folder(run) / str(v["file"])
            if path.is_file():
                return path
    raise VideoNotFound(f"run {run.id} has no video of episode {episode}")


def write_index(folder: Path, videos: list[dict[str, Any]]) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    runstore.write_json(folder / INDEX, videos)


def queue_videos(s: Session, run: Run, episodes: int = DEFAULT_EPISODES) -> Job:
    """A `video` job that renders `episodes` evaluation episodes of the run's final policy."""
    if run.status != "succeeded":
        raise NotFinished(f"run {run.id} is {run.status}: only a succeeded run has a policy to film")
    if not 1 <= episodes <= MAX_EPISODES:
        raise InputError(f"episodes must be from 1 to {MAX_EPISODES}, got {episodes}")
    return jobs.enqueue(s, kind="video", payload={"run_id": row_id(run), "episodes": episodes})
