"""The oracle pipeline (nothing -> dataset -> oracle labels -> training -> evaluation), the active
pipeline (the same with the labels collected in rounds, each round's pairs chosen from the labels
before it), and the plain-text tables that `paws train` and `paws run ...` print."""

from __future__ import annotations

from typing import Any, Optional

from storage import db
from storage import labels as store
from storage import runs as runstore
from storage.datasets import get_dataset
from storage.models import row_id
from storage.runspec import RunSpec
from trainer.behaviour.datasets import create_dataset
from trainer.labelling.active import select_batch
from trainer.labelling.oracle import label_batch, label_oracle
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
    dataset_id = row_id(create_dataset(task, episodes_per_level, segments, seed=seed))
    lab = label_oracle(dataset_id, pairs, TeacherConfig("expert"), seed=seed)
    spec = RunSpec.make(dataset_id=dataset_id, algo=algo, seed=seed, preset=preset,
                        batch_id=lab.batch_id, options=options)
    run_id, _ = train_in_process(spec.to_json(), echo=echo)
    return run_summary(run_id)


def rounds_table(rounds: list[dict[str, Any]]) -> str:
    """A plain-text table of an active pipeline's rounds: batch, scheme, pairs, labels so far, and
    the scheme's mean score of the chosen pairs against all candidates."""
    head = f"{'round':>5}  {'batch':>5}  {'scheme':<12} {'pairs':>5} {'labels':>6}  " \
           f"{'score chosen':>12} {'score candidates':>16}  answers"
    lines = [head, "-" * len(head)]
    for r in rounds:
        chosen, cands = r.get("score_chosen_mean"), r.get("score_candidates_mean")
        lines.append(f"{r['round']:>5}  {r['batch_id']:>5}  {r['scheme']:<12} {r['pairs']:>5} {r['labels']:>6}  "
                     f"{'-' if chosen is None else f'{chosen:.4f}':>12} "
                     f"{'-' if cands is None else f'{cands:.4f}':>16}  "
                     + " ".join(f"{k} {v}" for k, v in r["counts"].items()))
    return "\n".join(lines)


def active_pipeline(task: str, rounds: int, per_round: int, select: str = "disagreement", *,
                    algo: str = "paws", seed: int = 0, members: int = 5, diversity: bool = False,
                    episodes_per_level: int = 25, segments: Optional[int] = None,
                    dataset_id: Optional[int] = None, preset: str = "cpu",
                    options: Optional[dict[str, Any]] = None, model: Optional[dict[str, Any]] = None,
                    echo: bool = True) -> dict[str, Any]:
    """Dataset (made, or `dataset_id`) -> `rounds` rounds of `per_round` oracle labels -> one run
    on all of them. Round 1 is the paper's sparse sampling (no labels to learn from yet); every
    later round's pairs are chosen by `select` from the labels of the rounds before it. Returns
    {"dataset_id", "rounds": one dict a round, "run": the run's summary}."""
    if rounds < 1 or per_round < 1:
        raise ValueError(f"rounds and pairs per round must be >= 1, got {rounds} and {per_round}")
    store.check_selection_scheme(select)
    if not 2 <= members <= store.MAX_MEMBERS:
        raise ValueError(f"an ensemble has 2 to {store.MAX_MEMBERS} members, got {members}")
    RunSpec.make(dataset_id=1, algo=algo, seed=seed, preset=preset, options=options)  # validates first
    if dataset_id is None:
        segments = segments or max(4 * rounds * per_round, 200)
        if 2 * per_round > segments:
            raise ValueError(f"{per_round} sparse pairs need at least {2 * per_round} segments, got {segments}")
        dataset_id = row_id(create_dataset(task, episodes_per_level, segments, seed=seed))
    else:
        with db.session() as s:
            if get_dataset(s, dataset_id).task != task:
                raise ValueError(f"dataset {dataset_id} is not of task {task}")
    teacher = TeacherConfig("expert")
    first = label_oracle(dataset_id, per_round, teacher, seed=seed)
    done: list[dict[str, Any]] = [{"round": 1, "batch_id": first.batch_id, "scheme": "sparse", "pairs": first.comparisons,
             "counts": first.counts}]
    for r in range(2, rounds + 1):
        round_seed = seed * 1000 + r  # each round its own candidates, recorded on its batch
        choice = select_batch(dataset_id, per_round, select, [d["batch_id"] for d in done],
                              members=members, diversity=diversity, seed=round_seed, model=model)
        with db.session() as s:
            batch = store.create_batch(s, dataset_id=dataset_id, pairs=[(int(a), int(b)) for a, b in choice.pairs],
                                       scheme=select, seed=round_seed, selection=choice.record,
                                       name=f"{select}-r{r}-{per_round}-s{seed}")
            batch_id = row_id(batch)
        lab = label_batch(batch_id, teacher, seed)
        done.append({"round": r, "batch_id": batch_id, "scheme": select, "pairs": lab.comparisons,
                     "counts": lab.counts, "score_chosen_mean": choice.record["score_chosen_mean"],
                     "score_candidates_mean": choice.record["score_candidates_mean"]})
    total = 0
    for d in done:
        total += sum(v for k, v in d["counts"].items() if k != "skip")
        d["labels"] = total
    spec = RunSpec.make(dataset_id=dataset_id, algo=algo, seed=seed, preset=preset,
                        batch_ids=[d["batch_id"] for d in done], options=options)
    run_id, _ = train_in_process(spec.to_json(), echo=echo)
    return {"dataset_id": dataset_id, "rounds": done, "run": run_summary(run_id)}
