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


def train_in_process(spec: dict[str, Any], echo: bool = True,
                     progress: Optional[Callable[[int, int], None]] = None) -> tuple[int, str]:
    """`paws train`: create a run and train it here; returns (run id, final status)."""
    run_id = create_local_run(spec)
    return run_id, execute(run_id, progress=progress, echo=echo)


def run_summary(run_id: int) -> dict[str, Any]:
    with db.session() as s:
        return runstore.describe(runstore.get_run(s, run_id))


def results_table(rows: list[dict[str, Any]]) -> str:
    """A plain-text table of runs: success (max smoothed, last), return, status."""
    head = f"{'run':>4}  {'task':<16} {'algo':<17} {'seed':>4}  {'status':<9} " \
           f"{'success max':>11} {'success last':>12} {'return last':>11}"
    lines = [head, "-" * len(head)]
    for r in rows:
        s = r.get("summary") or {}

        def pct(k: str) -> str:
            v = s.get(k)
            return "-" if v is None else f"{100 * v:.0f} %"

        ret = s.get("eval/return/last")
        lines.append(f"{r['id']:>4}  {r['task']:<16} {r['algo']:<17} {r['seed']:>4}  {r['status']:<9} "
                     f"{pct('eval/success_rate/max_smoothed'):>11} {pct('eval/success_rate/last'):>12} "
                     f"{'-' if ret is None else f'{ret:.0f}':>11}")
    return "\n".join(lines)


def oracle_pipeline(task: str, pairs: int, *, algo: str = "paws", seed: int = 0,
                    episodes_per_level: int = 25, segments: Optional[int] = None,
                    preset: str = "cpu", options: Optional[dict[str, Any]] = None,
                    echo: bool = True) -> dict[str, Any]:
    """Nothing -> dataset -> oracle labels -> training -> evaluation; returns the run's summary."""
    from trainer.datasets import create_dataset
    from trainer.oracle import label_oracle
    from trainer.teachers import TeacherConfig

    segments = segments or max(4 * pairs, 200)
    if 2 * pairs > segments:
        raise ValueError(f"{pairs} sparse pairs need at least {2 * pairs} segments, got {segments}")
    ds = create_dataset(task, episodes_per_level, segments, seed=seed)
    lab = label_oracle(ds.id, pairs, TeacherConfig("expert"), seed=seed)
    spec = run_options(dataset_id=ds.id, algo=algo, seed=seed, preset=preset,
                       batch_id=lab.batch_id, options=options)
    run_id, _ = train_in_process(spec, echo=echo)
    return run_summary(run_id)
