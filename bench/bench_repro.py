"""The reproduction, in one command that survives being cut off and resumes.

    PAWS_DATA_DIR=paws-repro python bench/bench_repro.py --out bench/repro

What it runs (the defaults; Table 1, Table 3 and Fig. 3 of the paper at CPU size):
- main: every task x {paws, paws-state, bc, cpl, piql} x 5 seeds at 500 preferences;
- few labels: {paws, bc} at 50 preferences;
- early stopping: paws with Eq. 3 on the training preferences (`stop_on=train`) beside the
  default held-out rule;
- n_eff ablation: paws with target n_eff 0.02, 0.05, 0.1, 0.3, 0.5 on `--ablation-task`.
One dataset per task (`--behaviour checkpoints`: the shipped SAC checkpoints, the paper's kind of
data), oracle labels from the best level's log-probability, one sparse batch per seed and size.

Resuming: `plan.json` in `--out` records the dataset, batch and run id of every run as soon as
they exist, and `results.json` gets a row after every finished run. Started again with the same
arguments, the script skips finished runs, continues unfinished ones from their last checkpoint
(the store's run resumes) and starts the rest. `results.md` and the plots are rewritten after
every run, so a cut-off reproduction still has its table.
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing as mp
import os
import signal
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

MAIN_ALGOS = ("paws", "paws-state", "bc", "cpl", "piql")
NEFF_GRID = (0.02, 0.05, 0.1, 0.3, 0.5)
# The paper's Table 1 (success %, mean over 10 seeds) at (50, 500) preferences.
PAPER = {
    "door-open-v3": {"bc": (48, 52), "piql": (52, 83), "cpl": (36, 71), "paws": (65, 98)},
    "drawer-open-v3": {"bc": (54, 60), "piql": (58, 71), "cpl": (53, 79), "paws": (40, 75)},
    "sweep-into-v3": {"bc": (30, 58), "piql": (35, 66), "cpl": (26, 66), "paws": (36, 74)},
}


@dataclass(frozen=True)
class RunKey:
    task: str
    algo: str
    pairs: int
    seed: int
    variant: str = "default"  # default | stop=train | neff=0.3 ...
    options: dict[str, Any] = field(default_factory=dict, compare=False, hash=False)

    @property
    def id(self) -> str:
        return f"{self.task}/{self.algo}/n{self.pairs}/s{self.seed}/{self.variant}"


def matrix(args: argparse.Namespace) -> list[RunKey]:
    """Every run, in the order they start: the main comparison seed by seed across tasks first, so
    a reproduction cut off early still has whole seeds of it; then the variants."""
    keys: list[RunKey] = []
    for seed in args.seeds:
        for task in args.tasks:
            keys += [RunKey(task, algo, args.pairs, seed) for algo in args.algos]
        for teacher in args.teachers:  # the same pairs answered by another oracle (BC reads no labels)
            for task in args.tasks:
                keys += [RunKey(task, algo, args.pairs, seed, f"oracle={teacher}")
                         for algo in args.algos if algo != "bc"]
    for seed in args.seeds:
        for task in args.tasks:
            keys += [RunKey(task, algo, args.few_pairs, seed) for algo in args.few_label_algos]
            if "paws" in args.algos and args.stop_on_train:
                keys.append(RunKey(task, "paws", args.pairs, seed, "stop=train", {"stop_on": "train"}))
    if args.ablation_task:
        for seed in args.seeds:
            for neff in args.neff:
                if neff != 0.1 or args.ablation_task not in args.tasks:  # 0.1 is the main run
                    keys.append(RunKey(args.ablation_task, "paws", args.pairs, seed, f"neff={neff:g}",
                                       {"target_neff": neff}))
    return keys


# --- running ------------------------------------------------------------------------------------

def die_with_parent() -> None:
    """A worker stops when the reproduction process is killed (Linux's parent-death signal) instead
    of training on unseen; its run resumes from its checkpoint on the next start."""
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except OSError:
        pass


def execute_run(run_id: int) -> dict[str, Any]:
    """In a worker process: train (or resume) one run to its end; its summary row."""
    from trainer.service.pipeline import run_summary
    from trainer.service.train_job import execute

    t0 = time.monotonic()
    execute(run_id)
    row = run_summary(run_id)
    row["wall_s"] = time.monotonic() - t0
    return row


class Plan:
    """plan.json: what exists in the store for this reproduction (datasets, batches, run ids)."""

    def __init__(self, path: Path):
        self.path = path
        self.data: dict[str, dict] = json.loads(path.read_text()) if path.is_file() else {}
        for k in ("datasets", "batches", "runs"):
            self.data.setdefault(k, {})

    def save(self) -> None:
        tmp = self.path.with_suffix(".tmp")
        tmp.write_text(json.dumps(self.data, indent=1, sort_keys=True))
        os.replace(tmp, self.path)


def copy_batch(batch_id: int, teacher: str) -> int:
    """A new batch with the same comparisons as `batch_id`, for another teacher to answer."""
    from storage import db
    from storage import labels as store

    with db.session() as s:
        src = store.get_batch(s, batch_id)
        pairs = [(c.seg_1, c.seg_2) for c in store.comparisons(s, batch_id)]
        return store.create_batch(s, dataset_id=src.dataset_id, pairs=pairs, scheme=src.scheme,
                                  seed=src.seed, name=f"{src.name}-{teacher}").id


def prepare(keys: list[RunKey], args: argparse.Namespace, plan: Plan) -> dict[str, int]:
    """Datasets, oracle batches and run rows for every key (made once, found again on resume)."""
    from storage import db
    from storage import runs as runstore
    from storage.datasets import list_datasets
    from storage.runspec import RunSpec
    from trainer.behaviour.datasets import create_dataset
    from trainer.labelling.oracle import label_oracle
    from trainer.labelling.teachers import TeacherConfig
    from trainer.service.train_job import create_local_run

    # one torch thread a run: runs go side by side, a second thread beside busy cores only waits, and
    # results are reproducible bit for bit on one thread
    threads = 1
    with db.session() as s:  # a store that lost what the plan names (a new data folder): make it again
        have_ds = {d.id: d.task for d in list_datasets(s)}
        have_runs = {r.id for r in runstore.list_runs(s, limit=10**9)}
    for task in sorted({k.task for k in keys}):
        if have_ds.get(plan.data["datasets"].get(task)) != task:
            ds = create_dataset(task, args.episodes_per_level, args.segments, seed=0,
                                behaviour=args.behaviour)
            plan.data["datasets"][task] = ds.id
            plan.data["runs"] = {k: v for k, v in plan.data["runs"].items() if not k.startswith(f"{task}/")}
            plan.save()
    run_ids: dict[str, int] = {}
    labelled: set[str] = set()
    for key in sorted(keys, key=lambda k: k.variant.startswith("oracle=")):  # expert batches first
        ds_id = plan.data["datasets"][key.task]
        teacher = key.variant.removeprefix("oracle=") if key.variant.startswith("oracle=") else "expert"
        batch_key = f"{key.task}/n{key.pairs}/s{key.seed}" + ("" if teacher == "expert" else f"/{teacher}")
        if batch_key not in labelled:
            # the expert teacher: the best level's log-probability on checkpoint data; the same
            # batch is found again and nothing is labelled twice, so this is cheap on resume.
            # Another teacher answers a copy of the expert batch's pairs, in a batch of its own.
            batch_id = None
            if teacher != "expert":
                batch_id = plan.data["batches"].get(batch_key, {}).get("batch_id") or copy_batch(
                    plan.data["batches"][f"{key.task}/n{key.pairs}/s{key.seed}"]["batch_id"], teacher)
            lab = label_oracle(ds_id, key.pairs, TeacherConfig(teacher), seed=key.seed, batch_id=batch_id)
            labelled.add(batch_key)
            plan.data["batches"][batch_key] = {"batch_id": lab.batch_id, "ties": lab.ties, "labeller": lab.labeller}
            plan.save()
        run_id = plan.data["runs"].get(key.id)
        if run_id is None or run_id not in have_runs:
            opts = json.loads(args.option) | key.options
            opts.setdefault("runtime", {})["threads"] = threads
            spec = RunSpec.make(dataset_id=ds_id, algo=key.algo, seed=key.seed, preset=args.preset,
                                batch_id=plan.data["batches"][batch_key]["batch_id"], options=opts)
            run_id = create_local_run(spec.to_json())
            plan.data["runs"][key.id] = run_id
            plan.save()
        run_ids[key.id] = run_id
    return run_ids


# --- results ------------------------------------------------------------------------------------

def mean_2se(xs: list[float]) -> tuple[float, float, int]:
    xs = [x for x in xs if x is not None and not math.isnan(x)]
    if not xs:
        return float("nan"), float("nan"), 0
    m = sum(xs) / len(xs)
    if len(xs) < 2:
        return m, float("nan"), 1
    sd = math.sqrt(sum((x - m) ** 2 for x in xs) / (len(xs) - 1))
    return m, 2 * sd / math.sqrt(len(xs)), len(xs)


def groups(rows: list[dict], metric: str = "eval/success_rate/max_smoothed") -> dict[tuple, list[float]]:
    out: dict[tuple, list[float]] = {}
    for r in rows:
        if r["status"] == "succeeded":
            out.setdefault((r["task"], r["algo"], r["pairs"], r["variant"]), []).append(
                (r.get("summary") or {}).get(metric))
    return out


def pct(m: float, se: float) -> str:
    if math.isnan(m):
        return "-"
    return f"{100 * m:.0f}" + ("" if math.isnan(se) else f" ± {100 * se:.0f}")


def data_table(plan: Plan) -> list[str]:
    """The datasets' own Table 8: each level's measured success and return."""
    from storage import db
    from storage.datasets import get_dataset, load_metadata

    out = ["| task | level | behaviour | success (%) | mean return |", "| --- | --- | --- | ---: | ---: |"]
    for task, ds_id in sorted(plan.data["datasets"].items()):
        with db.session() as s:
            meta = load_metadata(get_dataset(s, ds_id))
        for i, lvl in enumerate(meta["levels"]):
            b = lvl["behaviour"]
            what = f"SAC {Path(b['checkpoint']).stem}" if b["kind"] == "sac" else f"scripted p={b['p_random']:g}"
            out.append(f"| {task} | L{i} | {what} | {100 * lvl['success_rate']:.0f} | {lvl['mean_return']:.0f} |")
    return out


def markdown(rows: list[dict], args: argparse.Namespace, plan: Plan) -> str:
    g = groups(rows)
    last = groups(rows, "eval/success_rate/last")
    out = [f"Command: `{' '.join(sys.argv)}`; {len(rows)} runs finished.", "",
           "Success (%, max of the 8-point moving average; mean ± 2 SE over seeds; paper = Table 1):", "",
           "| task | algorithm | preferences | variant | success | last | seeds | paper |",
           "| --- | --- | ---: | --- | ---: | ---: | ---: | ---: |"]
    for (task, algo, pairs, variant), v in sorted(g.items()):
        m, se, n = mean_2se(v)
        lm, lse, _ = mean_2se(last[(task, algo, pairs, variant)])
        paper = PAPER.get(task, {}).get(algo)
        ref = "-" if paper is None or variant != "default" or pairs not in (50, 500) else str(paper[pairs == 500])
        out.append(f"| {task} | {algo} | {pairs} | {variant} | {pct(m, se)} | {pct(lm, lse)} | {n} | {ref} |")
    # averages over tasks at 500 preferences (each task's seed mean, then the mean over tasks)
    out += ["", f"Average over tasks at {args.pairs} preferences (the expert oracle's labels, and each other "
            "oracle's; BC reads no labels):", "",
            "| algorithm | oracle | tasks | success | paper (same tasks) |", "| --- | --- | ---: | ---: | ---: |"]
    for variant in ["default", *(f"oracle={t}" for t in args.teachers)]:
        for algo in args.algos:
            per_task = {t: mean_2se(v)[0] for (t, a, p, var), v in g.items()
                        if a == algo and p == args.pairs and var == variant}
            if per_task:
                paper = [PAPER[t][algo][1] for t in per_task if algo in PAPER.get(t, {})]
                ref = ("-" if len(paper) != len(per_task) or args.pairs != 500 or variant != "default"
                       else f"{sum(paper) / len(paper):.0f}")
                oracle = variant.removeprefix("oracle=") if variant != "default" else "expert"
                out.append(f"| {algo} | {oracle} | {len(per_task)} | "
                           f"{100 * sum(per_task.values()) / len(per_task):.0f} | {ref} |")
    out += ["", "Datasets (Table 8 of our data):", "", *data_table(plan)]
    failed = [r for r in rows if r["status"] != "succeeded"]
    if failed:
        out += ["", f"{len(failed)} run(s) did not succeed: " +
                ", ".join(f"{r['key']} ({r['status']}: {r['error']})" for r in failed)]
    return "\n".join(out) + "\n"


def plots(rows: list[dict], out: Path, ablation_task: str | None, pairs: int) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    g = groups(rows)
    tasks = sorted({t for t, _, _, _ in g})
    fig, axes = plt.subplots(1, max(1, len(tasks)), figsize=(4.2 * max(1, len(tasks)), 3.6), squeeze=False)
    for ax, task in zip(axes[0], tasks):
        for algo in MAIN_ALGOS:
            pts = sorted((p, *mean_2se(v)[:2]) for (t, a, p, var), v in g.items()
                         if t == task and a == algo and var == "default")
            if pts:
                ax.errorbar([p for p, _, _ in pts], [100 * m for _, m, _ in pts],
                            yerr=[0 if math.isnan(se) else 100 * se for _, _, se in pts],
                            marker="o", capsize=3, label=algo)
        ax.set_xscale("log")
        ticks = sorted({p for (t, _, p, _) in g if t == task})
        ax.set_xticks(ticks, [str(p) for p in ticks])
        ax.set_title(task)
        ax.set_xlabel("preferences")
        ax.set_ylim(0, 100)
    axes[0][0].set_ylabel("success % (max smoothed, ± 2 SE)")
    axes[0][-1].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "success_vs_preferences.png", dpi=110)
    plt.close(fig)
    if ablation_task:
        pts = []
        for (t, a, p, var), v in g.items():
            if t == ablation_task and a == "paws" and p == pairs and (var.startswith("neff=") or var == "default"):
                pts.append((float(var[5:]) if var.startswith("neff=") else 0.1, *mean_2se(v)[:2]))
        if pts:
            pts.sort()
            fig, ax = plt.subplots(figsize=(4.5, 3.6))
            ax.errorbar([x for x, _, _ in pts], [100 * m for _, m, _ in pts],
                        yerr=[0 if math.isnan(se) else 100 * se for _, _, se in pts], marker="o", capsize=3)
            ax.set_xscale("log")
            ax.set_xlabel("target n_eff (fraction of D)")
            ax.set_ylabel("success % (max smoothed, ± 2 SE)")
            ax.set_title(f"PAWS, {ablation_task}, {pairs} preferences")
            ax.set_ylim(0, 100)
            fig.tight_layout()
            fig.savefig(out / "success_vs_neff.png", dpi=110)
            plt.close(fig)


def write(rows: list[dict], args: argparse.Namespace, plan: Plan) -> str:
    tmp = args.out / "results.json.tmp"
    tmp.write_text(json.dumps(rows, indent=1, default=str))
    os.replace(tmp, args.out / "results.json")
    md = markdown(rows, args, plan)
    (args.out / "results.md").write_text(md)
    plots(rows, args.out, args.ablation_task, args.pairs)
    return md


def main() -> None:
    from storage.runspec import PRESET_NAMES

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--tasks", nargs="+", default=["door-open-v3", "drawer-open-v3", "sweep-into-v3"])
    ap.add_argument("--algos", nargs="+", default=list(MAIN_ALGOS), help="at 500 preferences")
    ap.add_argument("--teachers", nargs="*", default=["advantage"],
                    help="oracles that also answer the main runs' pairs, beside the expert's log-probability")
    ap.add_argument("--few-label-algos", nargs="*", default=["paws", "bc"], help="also at 50 preferences")
    ap.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2, 3, 4])
    ap.add_argument("--pairs", type=int, default=500, help="preferences of the main runs")
    ap.add_argument("--few-pairs", type=int, default=50, help="preferences of the few-label runs")
    ap.add_argument("--ablation-task", default="drawer-open-v3", help="n_eff ablation task ('' for none)")
    ap.add_argument("--neff", nargs="+", type=float, default=list(NEFF_GRID))
    ap.add_argument("--no-stop-on-train", dest="stop_on_train", action="store_false",
                    help="leave out the PAWS arm with Eq. 3 on the training preferences")
    ap.add_argument("--behaviour", default="checkpoints", choices=["checkpoints", "scripted"])
    ap.add_argument("--episodes-per-level", type=int, default=250)
    ap.add_argument("--segments", type=int, default=10000)
    ap.add_argument("--preset", default="cpu", choices=PRESET_NAMES)
    ap.add_argument("--option", default="{}", help="JSON config overrides for every run")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--out", type=Path, default=Path("bench/repro"))
    ap.add_argument("--report-only", action="store_true", help="rewrite the table and plots from results.json")
    args = ap.parse_args()
    from trainer.algos import ALGOS

    for algo in [*args.algos, *args.few_label_algos]:
        if algo not in ALGOS:
            ap.error(f"unknown algorithm {algo!r}; known: {', '.join(ALGOS)}")
    args.out.mkdir(parents=True, exist_ok=True)
    plan = Plan(args.out / "plan.json")
    results_file = args.out / "results.json"
    rows: list[dict] = json.loads(results_file.read_text()) if results_file.is_file() else []
    if args.report_only:
        print(write(rows, args, plan))
        return

    settings = {"behaviour": args.behaviour, "episodes_per_level": args.episodes_per_level,
                "segments": args.segments, "preset": args.preset, "option": json.loads(args.option)}
    if plan.data.setdefault("settings", settings) != settings:
        ap.error(f"{args.out} holds a reproduction made with {plan.data['settings']}, not {settings}; "
                 "give another --out or the same settings")
    plan.save()
    keys = matrix(args)
    done = {r["key"] for r in rows}
    todo = [k for k in keys if k.id not in done]
    print(f"{len(keys)} runs: {len(done & {k.id for k in keys})} finished before, {len(todo)} to go "
          f"on {args.workers} workers", flush=True)
    run_ids = prepare(todo, args, plan)
    t0 = time.monotonic()
    # spawn, not fork: the parent has run torch (the SAC oracle) and a forked child can hang in its
    # thread pool before its first step
    with ProcessPoolExecutor(max_workers=args.workers, mp_context=mp.get_context("spawn"),
                             initializer=die_with_parent) as pool:
        futures = {pool.submit(execute_run, run_ids[k.id]): k for k in todo}
        for f in as_completed(futures):
            key = futures[f]
            row = {**f.result(), **{k: v for k, v in asdict(key).items() if k != "options"}, "key": key.id}
            rows.append(row)
            sm = (row.get("summary") or {}).get("eval/success_rate/max_smoothed")
            print(f"[{len(rows)}/{len(keys)}] {key.id} {row['status']} success(max smoothed)={sm} "
                  f"in {row['wall_s']:.0f}s", flush=True)
            write(rows, args, plan)
    print(write(rows, args, plan))
    print(f"total {time.monotonic() - t0:.0f}s; wrote {args.out}/results.{{json,md}} and plots")


if __name__ == "__main__":
    main()
