"""Method comparisons: every chosen algorithm trained on the same labels over the same seeds, one
run per (algorithm, seed) queued for the trainer workers, and the table that compares them.

The table is the reproduction's: per algorithm, success and return as the paper reports them (the
max of the 8-point moving average of the evaluation curve, the runs' summary
`eval/<metric>/max_smoothed`), mean ± 2 SE over the seeds whose run succeeded (`mean_2se`, which
the experiments' tables use too); and PAWS's lead over each other algorithm, paired by seed (PAWS
minus the other on every seed where both succeeded, then mean ± 2 SE over those seeds), which
removes what a seed's draws do to both. Success is a fraction (0..1), as in the runs' summaries.

A comparison's status comes from its runs: queued (none started), running, done (every run
ended) or cancelled (cancel asked; its queued runs are cancelled at once, running ones at their
next check).
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from typing import Any, Optional

from sqlmodel import Session, col, select

from storage import jobs, runspec
from storage import runs as runstore
from storage.errors import InputError
from storage.models import MethodComparison, MethodComparisonRun, Run, row_id, utcnow

BASELINE = "paws"  # the algorithm whose lead over each other one the table gives
METRICS = {"success": "eval/success_rate/max_smoothed", "return": "eval/return/max_smoothed"}
DEFAULT_SEEDS = 5
MAX_RUNS = 200


class ComparisonNotFound(LookupError):
    pass


def mean_2se(xs: Sequence[Optional[float]]) -> tuple[float, float, int]:
    """Mean, 2 standard errors (NaN for one value) and count, missing and NaN values left out."""
    kept = [x for x in xs if x is not None and not math.isnan(x)]
    if not kept:
        return float("nan"), float("nan"), 0
    m = sum(kept) / len(kept)
    if len(kept) < 2:
        return m, float("nan"), 1
    sd = math.sqrt(sum((x - m) ** 2 for x in kept) / (len(kept) - 1))
    return m, 2 * sd / math.sqrt(len(kept)), len(kept)


def default_algos() -> list[str]:
    """Every registered algorithm, read when asked (a newly registered one is in), PAWS first;
    PAWS's own variants (`paws-<something>`: another advantage model or input) are left out."""
    names = [a for a in runspec.ALGO_NAMES if not a.startswith(BASELINE + "-")]
    return sorted(names, key=lambda a: a != BASELINE)


def merged(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    """`base` with `over` on top, nested mappings merged key by key."""
    out = dict(base)
    for k, v in over.items():
        out[k] = merged(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def run_specs(*, dataset_id: int, labels: dict[str, Any], algos: Sequence[str], seeds: Sequence[int],
              preset: str = "cpu", options: Optional[dict[str, Any]] = None,
              algo_options: Optional[dict[str, dict[str, Any]]] = None) -> list[runspec.RunSpec]:
    """The runs a comparison asks for, one per (algorithm, seed), each validated (InputError, or
    pydantic's ValidationError for a rule of the spec itself, naming what is wrong) before any is queued.
    `options` go to every run, `algo_options[algo]` on top of them to that algorithm's."""
    options, algo_options = options or {}, algo_options or {}
    if not algos:
        raise InputError("a comparison needs at least one algorithm")
    if not seeds:
        raise InputError("a comparison needs at least one seed")
    for name, values in (("algorithm", algos), ("seed", seeds)):
        twice = sorted({str(v) for v in values if list(values).count(v) > 1})
        if twice:
            raise InputError(f"{name} named twice: {', '.join(twice)}")
    for algo in algos:
        runspec.check_algo(algo)
    if stray := sorted(set(algo_options) - set(algos)):
        raise InputError(f"algo_options for an algorithm the comparison does not run: {', '.join(stray)}")
    if "seed" in options or any("seed" in o for o in algo_options.values()):
        raise InputError("option 'seed' is not for a comparison: its seeds are `seeds`")
    if len(algos) * len(seeds) > MAX_RUNS:
        raise InputError(f"{len(algos)} algorithms x {len(seeds)} seeds is over {MAX_RUNS} runs")
    specs = []
    for algo in algos:
        opts = merged(options, algo_options.get(algo, {}))
        try:
            runspec.check_options(algo, opts)
        except InputError as e:
            raise InputError(f"{algo}: {e}") from None
        for seed in seeds:
            specs.append(runspec.RunSpec.make(dataset_id=dataset_id, algo=algo, seed=seed, preset=preset,
                                              options=opts, **labels))
    return specs


def queue_comparison(s: Session, specs: Sequence[runspec.RunSpec], *, request: dict[str, Any],
                     videos: int = 0) -> tuple[MethodComparison, list[Run]]:
    """The comparison of `specs` (`run_specs`; one dataset and label selection), its runs queued
    for the trainer workers as `POST /api/train` queues one; each run that succeeds gets a video
    job for `videos` episodes of its policy (`storage.videos`; 0: none). `request` is stored as
    what was asked. NotFound / ValueError (nothing stored) when the selection names what is not
    there."""
    if not specs:
        raise InputError("a comparison needs at least one run")
    ds = runstore.check_selection(s, specs[0])
    row = MethodComparison(dataset_id=row_id(ds), task=ds.task, spec_json=json.dumps(request, sort_keys=True),
                           created_at=utcnow())
    s.add(row)
    s.flush()
    out = []
    for spec in specs:
        run = runstore.create_run(s, task=ds.task, algo=spec.algo, seed=spec.seed, dataset_id=row_id(ds),
                                  config=spec.to_json())
        s.add(MethodComparisonRun(run_id=row_id(run), comparison_id=row_id(row)))
        out.append(run)
    s.commit()  # the comparison and its runs, then their jobs (a run without one yet is queued)
    for run in out:
        payload = {"run_id": row_id(run), **({"videos": videos} if videos else {})}
        run.job_id = row_id(jobs.enqueue(s, kind="train", payload=payload))
        s.add(run)
    s.commit()
    return row, out


def get_comparison(s: Session, comparison_id: int) -> MethodComparison:
    row = s.get(MethodComparison, comparison_id)
    if row is None:
        raise ComparisonNotFound(f"no comparison with id {comparison_id}")
    return row


def list_comparisons(s: Session, *, dataset_id: Optional[int] = None, limit: int = 100) -> list[MethodComparison]:
    q = select(MethodComparison).order_by(col(MethodComparison.id).desc()).limit(limit)
    if dataset_id is not None:
        q = q.where(MethodComparison.dataset_id == dataset_id)
    return list(s.exec(q))


def comparison_runs(s: Session, comparison_id: int) -> list[Run]:
    """The comparison's runs in the order they were queued, each brought in line with its job
    (`runs.sync_with_job`)."""
    q = (select(Run).join(MethodComparisonRun, col(MethodComparisonRun.run_id) == Run.id)
         .where(MethodComparisonRun.comparison_id == comparison_id).order_by(col(Run.id)))
    return [runstore.sync_with_job(s, r) for r in s.exec(q)]


def cancel(s: Session, comparison_id: int) -> MethodComparison:
    """Cancel every run of the comparison that has not ended (`POST /api/runs/{id}/cancel` on each)."""
    row = get_comparison(s, comparison_id)
    row.cancel_requested = True
    s.add(row)
    for run in comparison_runs(s, comparison_id):
        if run.status in runstore.FINAL:
            continue
        runstore.request_cancel(s, row_id(run))
        if run.job_id is not None:
            jobs.request_cancel(s, job_id=run.job_id)
    s.commit()
    return row


def _number(x: float) -> Optional[float]:
    return None if math.isnan(x) else x


def _value(run: Run, key: str) -> Optional[float]:
    if run.status != "succeeded" or not run.summary_json:
        return None
    v = json.loads(run.summary_json).get(key)
    return None if v is None or not math.isfinite(v) else float(v)


def table(runs: Sequence[Run], algos: Sequence[str]) -> list[dict[str, Any]]:
    """Per algorithm (in `algos`' order): seeds in (its succeeded runs), and for each metric its
    mean and 2 SE over them (None where there is none, or one for the SE)."""
    out = []
    for algo in algos:
        mine = [r for r in runs if r.algo == algo]
        row: dict[str, Any] = {"algo": algo, "seeds": sum(r.status == "succeeded" for r in mine)}
        for name, key in METRICS.items():
            m, se, _ = mean_2se([_value(r, key) for r in mine])
            row[f"{name}_mean"], row[f"{name}_2se"] = _number(m), _number(se)
        out.append(row)
    return out


def leads(runs: Sequence[Run], algos: Sequence[str], baseline: str = BASELINE) -> list[dict[str, Any]]:
    """PAWS's lead over each other algorithm, paired by seed: per metric, the mean and 2 SE over
    the seeds where both runs succeeded of PAWS minus the other, the seeds in, and on how many of
    them PAWS is ahead on success. Empty when the comparison has no PAWS."""
    if baseline not in algos:
        return []
    by = {(r.algo, r.seed): r for r in runs}
    out = []
    for other in (a for a in algos if a != baseline):
        row: dict[str, Any] = {"algo": other, "baseline": baseline}
        for name, key in METRICS.items():
            diffs = []
            for (algo, seed), run in sorted(by.items()):
                if algo != baseline or (other, seed) not in by:
                    continue
                a, b = _value(run, key), _value(by[(other, seed)], key)
                if a is not None and b is not None:
                    diffs.append(a - b)
            m, se, n = mean_2se(diffs)
            row[f"{name}_lead_mean"], row[f"{name}_lead_2se"] = _number(m), _number(se)
            if name == "success":
                row["seeds"], row["ahead"] = n, sum(d > 0 for d in diffs)
        out.append(row)
    return out


def status_of(row: MethodComparison, runs: Sequence[Run]) -> str:
    if row.cancel_requested and all(r.status in runstore.FINAL for r in runs):
        return "cancelled"
    if all(r.status in runstore.FINAL for r in runs):
        return "done"
    return "queued" if all(r.status == "queued" for r in runs) else "running"


def run_counts(runs: Sequence[Run]) -> dict[str, int]:
    """Runs done (succeeded), queued, running, failed and cancelled."""
    names = {"succeeded": "done", "queued": "queued", "running": "running", "failed": "failed",
             "cancelled": "cancelled"}
    out = dict.fromkeys(names.values(), 0)
    for r in runs:
        out[names[r.status]] += 1
    return out


def describe(s: Session, row: MethodComparison) -> dict[str, Any]:
    """The comparison as the API gives it: what was asked, status, run counts, each run, the
    table and the leads (over the runs that have succeeded so far)."""
    runs = comparison_runs(s, row_id(row))
    spec = json.loads(row.spec_json)
    algos = spec["algos"]
    return {
        "id": row.id, "dataset_id": row.dataset_id, "task": row.task, "labels": spec["labels"],
        "algos": algos, "seeds": spec["seeds"], "preset": spec["preset"], "options": spec["options"],
        "algo_options": spec.get("algo_options") or {},
        "videos": int(spec.get("videos") or 0),
        "status": status_of(row, runs), "runs": run_counts(runs),
        "run_list": [{"id": r.id, "algo": r.algo, "seed": r.seed, "status": r.status, "step": r.step,
                      "total_steps": r.total_steps, "error": r.error,
                      **{name: _value(r, key) for name, key in METRICS.items()}} for r in runs],
        "table": table(runs, algos), "leads": leads(runs, algos),
        "created_at": row.created_at.isoformat() if row.created_at else None,
    }
