"""Running a training run: from a `Run` row to a trained, evaluated policy and a final status.

Used in-process by `paws train` and by the worker's `train` job handler. A run resumes from its
folder's last checkpoint, so a worker killed mid-run leaves it recoverable: the job is re-queued
(`storage.jobs.recover_stale`), the next worker calls `execute` again and training continues from
the checkpoint; a job out of attempts fails and the run with it (`storage.runs.sync_with_job`).
"""

from __future__ import annotations

import json
import logging
import traceback
from typing import Any, Callable, Optional

from storage import db
from storage import runs as runstore
from trainer.algos import algo_module
from trainer.config import build, merge, to_dict
from trainer.metrics import Cancelled, Tracker
from trainer.provenance import git_revision

log = logging.getLogger(__name__)

PRESET_NAMES = ("cpu", "paper")


def run_options(*, dataset_id: int, algo: str, seed: int, preset: str = "cpu",
                batch_id: Optional[int] = None, labeller: Optional[str] = None,
                human: bool = False, options: Optional[dict[str, Any]] = None) -> dict[str, Any]:
    """The JSON-able description of a run that a Run row stores (before defaults are resolved)."""
    data: dict[str, Any] = {"dataset_id": dataset_id}
    if batch_id is not None:
        data["batch_id"] = batch_id
    if labeller is not None:
        data["labeller"] = labeller
    if human:
        data["labeller_kind"] = "human"
    return {"algo": algo, "preset": preset, "seed": seed, "data": data, "options": options or {}}


def resolve(spec: dict[str, Any]):  # noqa: ANN201 - (module, Config)
    """The algorithm module and its typed Config: preset, then the options, then data and seed."""
    mod, fixed = algo_module(spec["algo"])
    preset = spec.get("preset", "cpu")
    if preset not in PRESET_NAMES:
        raise ValueError(f"unknown preset {preset!r}; known: {', '.join(PRESET_NAMES)}")
    opts = merge(merge(mod.PRESETS.get(preset, {}), fixed), spec.get("options", {}))
    opts = merge(opts, {"data": spec["data"], "seed": spec["seed"]})
    return mod, build(mod.Config, opts)


def create_local_run(spec: dict[str, Any]) -> int:
    """A run row for in-process training (no job); validates the spec first."""
    from storage.datasets import get_dataset

    _, cfg = resolve(spec)
    with db.session() as s:
        ds = get_dataset(s, spec["data"]["dataset_id"])
        row = runstore.create_run(s, task=ds.task, algo=spec["algo"], seed=spec["seed"],
                                  dataset_id=ds.id, config=spec, git_revision=git_revision(),
                                  total_steps=cfg.steps)
        return row.id


class StoreSink:
    """Tracker sink writing metric points to the store (and dropping redone ones on resume)."""

    def __init__(self, run_id: int):
        self.run_id = run_id

    def __call__(self, step: int, values: dict[str, float]) -> None:
        with db.session() as s:
            runstore.add_metrics(s, self.run_id, step, values)

    def truncate(self, step: int, keep: tuple[str, ...] = ()) -> None:
        with db.session() as s:
            runstore.drop_metrics_after(s, self.run_id, step, keep)


def execute(run_id: int, *, should_stop: Optional[Callable[[], bool]] = None,
            progress: Optional[Callable[[int, int], None]] = None, echo: bool = False) -> str:
    """Train run `run_id` to its end; returns the final status (succeeded, failed or cancelled)."""
    with db.session() as s:
        row = runstore.get_run(s, run_id)
        if row.status in runstore.FINAL:
            return row.status
        runstore.mark_running(s, run_id, git_revision=git_revision())
        spec = json.loads(row.config_json)
        folder = runstore.run_folder(row)
    try:
        mod, cfg = resolve(spec)
        runstore.write_json(folder / "config.json", {"algo": spec["algo"], "preset": spec.get("preset"),
                                                     "config": to_dict(cfg)})
        runstore.write_json(folder / "provenance.json", {"git_revision": git_revision()})
    except Exception as e:  # noqa: BLE001 - a bad spec fails the run with the reason
        return _finish(run_id, "failed", error=f"invalid run options: {e}")

    def stop() -> bool:
        if should_stop is not None and should_stop():
            return True
        with db.session() as s:
            return runstore.cancel_requested(s, run_id)

    def on_progress(step: int, total: int) -> None:
        with db.session() as s:
            runstore.set_progress(s, run_id, step, total)
        if progress is not None:
            progress(step, total)

    tracker = Tracker(folder, sink=StoreSink(run_id), should_stop=stop, progress=on_progress,
                      echo=echo)
    try:
        result = mod.train(cfg, tracker)
    except Cancelled:
        return _finish(run_id, "cancelled")
    except Exception as e:  # noqa: BLE001 - recorded on the run
        log.error("run %s failed:\n%s", run_id, traceback.format_exc())
        return _finish(run_id, "failed", error=f"{type(e).__name__}: {e}")
    runstore.write_json(folder / "summary.json", result.summary)
    return _finish(run_id, "succeeded", summary=result.summary)


def _finish(run_id: int, status: str, summary: Optional[dict] = None,
            error: Optional[str] = None) -> str:
    with db.session() as s:
        runstore.finish_run(s, run_id, status, summary=_finite(summary), error=error)
    return status


def _finite(summary: Optional[dict]) -> Optional[dict]:
    if summary is None:
        return None
    import math

    return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in summary.items()}


def train_handler(job, ctx) -> None:  # noqa: ANN001 - (storage.jobs.Job, trainer.worker.JobContext)
    """The worker's `train` handler: payload {"run_id": int}."""
    from trainer.worker import Cancelled as JobCancelled

    run_id = int(job.payload["run_id"])
    state = execute(run_id, should_stop=ctx.cancelled,
                    progress=lambda step, total: ctx.heartbeat(step / max(total, 1),
                                                               f"step {step}/{total}"))
    with db.session() as s:
        row = runstore.get_run(s, run_id)
        ctx.result = {"run_id": run_id, "status": state,
                      "summary": json.loads(row.summary_json or "null")}
    if state == "cancelled":
        raise JobCancelled()
    if state == "failed":
        raise RuntimeError(row.error or "run failed")
