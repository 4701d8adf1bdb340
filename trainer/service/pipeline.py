"""The oracle pipeline (nothing -> dataset -> oracle labels -> training -> evaluation) and the
plain-text results table that `paws train` and `paws run oracle-pipeline` print."""

from __future__ import annotations

from typing import Any, Optional

from storage import db
from storage import runs as runstore
from storage.runspec import RunSpec
from trainer.behaviour.datasets import create_dataset
from trainer.labelling.oracle import label_oracle
from trainer.labelling.teachers import TeacherConfig
from trainer.service.train_job import train_in_process


def run_summary(run_id: int) -> dict[str, Any]:
    with db.session() as s:
        return runstore.describe(runstore.get_run(s, run_id))


def _pct(summary: dict[str, Any], key: str) -> str:
    v = summary.get(key)
    return "-" if v is None else f"{100 * v:.0f} %"


def results_table(rows: list[dict[str, Any]]) -> str:
    """A plain-text table of runs: success (max smoothed, last), return, status."""
    head = f"{'run':>4}  {'task':<16} {'algo':<17} {'seed':>4}  {'status':<9} " \
           f"{'success max':>11} {'success last':>12} {'return last':>11}"
    lines = [head, "-" * len(head)]
    for r in rows:
        s = r.get("summary") or {}
        ret = s.get("eval/return/last")
        lines.append(f"{r['id']:>4}  {r['task']:<16} {r['algo']:<17} {r['seed']:>4}  {r['status']:<9} "
                     f"{_pct(s, 'eval/success_rate/max_smoothed'):>11} {_pct(s, 'eval/success_rate/last'):>12} "
                     f"{'-' if ret is None else f'{ret:.0f}':>11}")
    return "\n".join(lines)


def oracle_pipeline(task: str, pairs: int, *, algo: str = "paws", seed: int = 0,
                    episodes_per_level: int = 25, segments: Optional[int] = None,
                    preset: str = "cpu", options: Optional[dict[str, Any]] = None,
                    echo: bool = True) -> dict[str, Any]:
    """Nothing -> dataset -> oracle labels -> training -> evaluation; returns the run's summary."""
    segments = segments or max(4 * pairs, 200)
    if 2 * pairs > segments:
        raise ValueError(f"{pairs} sparse pairs need at least {2 * pairs} segments, got {segments}")
    ds = create_dataset(task, episodes_per_level, segments, seed=seed)
    lab = label_oracle(ds.id, pairs, TeacherConfig("expert"), seed=seed)
    spec = RunSpec.make(dataset_id=ds.id, algo=algo, seed=seed, preset=preset,
                        batch_id=lab.batch_id, options=options)
    run_id, _ = train_in_process(spec.to_json(), echo=echo)
    return run_summary(run_id)
