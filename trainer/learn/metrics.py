"""The metric logger every algorithm reports to, and the run's checkpoints and cancellation.

Keys are namespaced (docs/training.md lists them): `train/...`, `eval/success_rate`, `eval/return`,
`eval/...`, `labels/...`, `perf/...`. A `Tracker` keeps every point in memory, appends it to the
run folder's `metrics.jsonl` when it has a folder, and hands it to a `sink` (the store, for the
dashboard). People get one compact line per interval.
"""

from __future__ import annotations

import json
import logging
import math
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, Optional

import torch

log = logging.getLogger(__name__)


class Cancelled(Exception):
    """Work was asked to stop: a run at its next checkpoint boundary (raised by the Tracker), or a
    worker's job handler (the job then ends as `cancelled`)."""


def read_history(folder: Path) -> dict[str, list[tuple[int, float]]]:
    """Every point of the run folder's `metrics.jsonl`, key by key as (step, value) in the order
    logged (none if it has no such file)."""
    history: dict[str, list[tuple[int, float]]] = {}
    path = folder / "metrics.jsonl"
    if not path.is_file():
        return history
    for line in path.read_text().splitlines():
        if line.strip():
            rec = json.loads(line)
            step = rec.pop("step")
            for k, v in rec.items():
                history.setdefault(k, []).append((step, v))
    return history


class Tracker:
    def __init__(self, folder: Optional[Path] = None,
                 sink: Optional[Callable[[int, dict[str, float]], None]] = None,
                 should_stop: Optional[Callable[[], bool]] = None,
                 progress: Optional[Callable[[int, int], None]] = None,
                 echo: bool = False):
        self.folder = Path(folder) if folder is not None else None
        self.sink = sink
        self.should_stop = should_stop
        self.progress = progress
        self.echo = echo
        self.history: dict[str, list[tuple[int, float]]] = {}
        self._t0 = time.monotonic()
        if self.folder is not None:
            (self.folder / "checkpoints").mkdir(parents=True, exist_ok=True)
            self.history = read_history(self.folder)

    # --- metrics -------------------------------------------------------------------------
    def log(self, step: int, values: dict[str, float]) -> None:
        """Record a point: the sink first (the store, whose write checks that the run is still this
        process's, and raises where it is not), then the history and the run folder's
        `metrics.jsonl`, so that a process that lost its run appends no line after the new
        holder has rewritten the file."""
        values = {k: float(v) for k, v in values.items() if v is not None and not _bad(v)}
        if self.sink is not None:
            self.sink(int(step), values)
        for k, v in values.items():
            self.history.setdefault(k, []).append((int(step), v))
        if self.folder is not None:
            with open(self.folder / "metrics.jsonl", "a") as f:
                f.write(json.dumps({"step": int(step), **values}) + "\n")

    def line(self, step: int, total: int, values: dict[str, float]) -> None:
        """One compact line for people: step, elapsed time and a few values."""
        if self.progress is not None:
            self.progress(step, total)
        if not self.echo:
            return
        parts = " ".join(f"{k.split('/')[-1]}={v:.3g}" for k, v in values.items())
        sys.stderr.write(f"[{step:>6}/{total}] {time.monotonic() - self._t0:6.0f}s {parts}\n")
        sys.stderr.flush()

    def curve(self, key: str) -> list[float]:
        return [v for _, v in self.history.get(key, [])]

    # --- checkpoints ---------------------------------------------------------------------
    def save_checkpoint(self, state: dict[str, Any]) -> None:
        """Write `checkpoints/last.pt` atomically and forget nothing already logged."""
        if self.folder is None:
            return
        path = self.folder / "checkpoints" / "last.pt"
        tmp = path.with_suffix(".pt.part")
        torch.save(state, tmp)
        os.replace(tmp, path)

    def load_checkpoint(self, keep: tuple[str, ...] = ()) -> Optional[dict[str, Any]]:
        """The last checkpoint, if any. Points logged after it are dropped, as they will be logged
        again; keys starting with a prefix in `keep` (a finished earlier phase) are kept. Without a
        checkpoint every point is dropped: the run starts over."""
        if self.folder is None:
            return None
        path = self.folder / "checkpoints" / "last.pt"
        if not path.is_file():
            self.truncate(-1)
            return None
        state = torch.load(path, map_location="cpu", weights_only=False)
        self.truncate(int(state["step"]), keep)
        log.info("resuming from %s at step %s", path, state["step"])
        return state

    def save_artifact(self, name: str, obj: Any) -> None:
        if self.folder is None:
            return
        torch.save(obj, self.folder / "checkpoints" / name)

    def truncate(self, step: int, keep: tuple[str, ...] = ()) -> None:
        self.history = {k: [(s, v) for s, v in pts if s <= step or k.startswith(keep)]
                        for k, pts in self.history.items()}
        if self.folder is not None:
            with open(self.folder / "metrics.jsonl.part", "w") as f:
                for rec in self._records():
                    f.write(json.dumps(rec) + "\n")
            os.replace(self.folder / "metrics.jsonl.part", self.folder / "metrics.jsonl")
        if self.sink is not None and hasattr(self.sink, "truncate"):
            self.sink.truncate(step, keep)

    def _records(self) -> list[dict[str, Any]]:
        by_step: dict[int, dict[str, float]] = {}
        for k, pts in self.history.items():
            for s, v in pts:
                by_step.setdefault(s, {})[k] = v
        return [{"step": s, **vals} for s, vals in sorted(by_step.items())]


    # --- cancellation --------------------------------------------------------------------
    def check_cancel(self) -> None:
        if self.should_stop is not None and self.should_stop():
            raise Cancelled("cancellation requested")


def _bad(v: Any) -> bool:
    """NaN or infinite, whatever the number's type (Python, numpy or a 0-d tensor)."""
    return not math.isfinite(float(v))
