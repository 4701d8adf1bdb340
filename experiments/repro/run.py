"""The reproduction, in one command that survives being cut off and resumes.

    PAWS_DATA_DIR=paws-repro python -m experiments.repro --out experiments/repro

What it runs (the defaults; Table 1, Table 3 and Fig. 3 of the paper at CPU size):
- main: every task x {paws, paws-state, bc, cpl, piql} x 5 seeds at 500 preferences;
- another oracle: the first seed's pairs answered by the `advantage` oracle too, for every
  algorithm that reads labels (`--teachers`, `--teacher-seeds`);
- few labels: {paws, bc} at 50 preferences (BC reads no labels: its row at 50 is its run at 500,
  the same run to the bit, so it is not trained twice);
- early stopping: paws with Eq. 3 on the training preferences (`stop_on=train`, up to 5000
  advantage-model steps) beside the held-out rule (the runs named `default`, PAWS's default when the
  matrix was planned), after each seed's main runs;
- n_eff ablation: paws with target n_eff 0.02, 0.05, 0.1, 0.3, 0.5 on `--ablation-task`, under the
  stopping rule that the pre-registered rule picks (it waits for it); if that is Eq. 3 on the
  training preferences, paws-state runs under it too at the main size.
One dataset per task (`--behaviour checkpoints`: the shipped SAC checkpoints, the paper's kind of
data), oracle labels from the best level's log-probability, one sparse batch per seed and size.

What it reports, by the tasks' domain: MetaWorld tasks their success (Table 1, the means over the
tasks and PAWS's paired leads against the issue's goals); locomotion tasks (HalfCheetah-v5,
Hopper-v5, Walker2d-v5) their return (Table 2: each task on its own, PAWS-MLP's lead over each
other algorithm paired by seed, and whether it is ahead of every other on each task). Per
algorithm overrides (`--algo-option paws='{"target_neff": 0.3}'`, the paper's on locomotion) go
over `--option` and are recorded in the plan.

Resuming: `plan.json` in `--out` records the dataset, batch and run id of every run as soon as
they exist, and `results.json` gets a row after every finished run. Started again with the same
arguments, the script skips finished runs, continues unfinished ones from their last checkpoint
(the store's run resumes) and starts the rest. `results.md` and the plots are rewritten after
every run, so a cut-off reproduction still has its table.

Views: a command's tasks and algorithms are one view of its `--out`. Another command on the same
`--out` with other tasks or algorithms (`--view NAME`) shares its plan, data and finished runs (a
run whose key is finished already is found, not run again) and writes its own table
(results-NAME.md) and page blocks (NAME-results, NAME-returns), each of its own runs only. A view
may have no algorithm at the main size (`--algos` with none: Fig. 3c's, the n_eff sweep at 50
preferences beside PAWS's own runs there). One start at a time holds `--out`
(its `.lock`): two would each rewrite results.json from their own rows.

Where the runs go: a pool of `--workers` local processes by default; with `--ray`, one Ray task a
run on a local Ray (`--workers` CPUs) or the cluster at `--address` (`trainer.service.sweep`, which
`paws sweep` uses too; nodes must mount the data folder at the same path).
"""

from __future__ import annotations

import argparse
import fcntl
import json
import math
import os
import statistics
import sys
import time
from pathlib import Path

from experiments.report import data_digest
from experiments.repro.matrix import MAIN_ALGOS, NEFF_GRID, drop_label_free_twins, matrix, parse_algo_options, waiting
from experiments.repro.page import DEFAULT_VIEW, VIEW_NAME, write
from experiments.repro.pairing import LOCOMOTION, metric_of
from experiments.repro.tables import missing_datasets
from trainer.service.sweep import Plan, RunKey, Settings, key_row, metric_text, prepare, run_in_processes, run_on_ray


def hours_left(rows: list[dict], left: list[RunKey], workers: int) -> float | None:
    """Compute still to go, in hours: each unfinished run costs the median wall time of the finished
    runs of its algorithm and variant (else of its algorithm, else of all), shared over `workers`.
    The median, because a run taken over from an earlier start records only its own last part."""
    walls = [(r["algo"], r["variant"], r["wall_s"]) for r in rows
             if math.isfinite(r.get("wall_s") or math.nan) and "twin_of" not in r]
    if not walls:
        return None

    def median(sel: list[float]) -> float | None:
        return statistics.median(sel) if sel else None

    overall = median([w for *_, w in walls])
    cost = sum(median([w for a, v, w in walls if (a, v) == (k.algo, k.variant)])
               or median([w for a, _, w in walls if a == k.algo]) or overall for k in left)
    return cost / max(workers, 1) / 3600


def to_go_text(rows: list[dict], left: list[RunKey], workers: int) -> str:
    """'N runs to go: about H h on W workers', or '' when nothing is left or nothing can price it."""
    eta = hours_left(rows, left, workers) if left else None
    on = f"{workers} worker{'s' if workers != 1 else ''}"
    return f"{len(left)} runs to go: about {eta:.1f} h on {on} at the finished runs' pace" if eta else ""


def run_keys(todo: list[RunKey], left: list[RunKey], rows: list[dict], args: argparse.Namespace, plan: Plan,
             settings: Settings) -> None:
    """Make and run `todo`'s runs, taking over those an earlier start left unfinished; each finished
    run's row goes into `rows` (and the results are rewritten) and its key out of `left`, the runs
    still to go."""
    from trainer.service.train_job import take_over

    run_ids = prepare(todo, settings, plan)
    # runs an earlier start left running are held (and heartbeaten) by this one
    taken = sum(take_over(run_ids[k.id]) for k in todo)
    if taken:
        print(f"holding {taken} unfinished runs of earlier starts (their old jobs ended)", flush=True)
    key_of = {run_ids[k.id]: k for k in todo}
    if to_go := to_go_text(rows, left, args.workers):
        print(to_go, flush=True)
    total = len(matrix(args, rows))

    def finished(run_id: int, result: dict) -> None:
        key = key_of[run_id]
        row = {**key_row(key, result), "data_digest": data_digest(result["dataset_id"])}
        rows.append(row)
        sm = (row.get("summary") or {}).get(metric_of(key.task))
        said = "return" if key.task in LOCOMOTION else "success"
        left.remove(key)
        to_go = to_go_text(rows, left, args.workers)
        took = f"in {row['wall_s']:.0f}s" if math.isfinite(row["wall_s"]) else "(ended before this start)"
        print(f"[{len(rows)}/{total}] {key.id} {row['status']} {said}(max smoothed)={metric_text(sm)} {took}"
              + (f"; {to_go}" if to_go else ""), flush=True)
        write(rows, args, plan)

    ids = [run_ids[k.id] for k in todo]
    if args.ray:
        run_on_ray(ids, finished, address=args.address, num_cpus=None if args.address else args.workers)
    else:
        run_in_processes(ids, args.workers, finished)


def settings_of(args: argparse.Namespace, algo_options: dict[str, dict]) -> Settings:
    """How the command's datasets and runs are made (`--algo-option`'s overrides as `algo_options`)."""
    return Settings(behaviour=args.behaviour, episodes_per_level=args.episodes_per_level,
                    segments=args.segments, segment_len=getattr(args, "segment_len", None),
                    scheme=getattr(args, "scheme", "sparse"), preset=args.preset,
                    options=json.loads(args.option), algo_options=algo_options)


def main() -> None:
    from storage.runspec import PRESET_NAMES

    ap = argparse.ArgumentParser(prog="python -m experiments.repro", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--tasks", nargs="+", default=["door-open-v3", "drawer-open-v3", "sweep-into-v3"])
    ap.add_argument("--algos", nargs="*", default=list(MAIN_ALGOS),
                    help="at 500 preferences (none: a view of only the few-label runs or the n_eff ablation)")
    ap.add_argument("--teachers", nargs="*", default=["advantage"],
                    help="oracles that also answer the main runs' pairs, beside the expert's log-probability")
    ap.add_argument("--teacher-seeds", nargs="*", type=int, default=[0],
                    help="the seeds whose pairs the --teachers also answer (a diagnosis: one seed by default)")
    ap.add_argument("--few-label-algos", nargs="*", default=["paws", "bc"], help="also at 50 preferences")
    ap.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2, 3, 4])
    ap.add_argument("--pairs", type=int, default=500, help="preferences of the main runs")
    ap.add_argument("--few-pairs", type=int, default=50, help="preferences of the few-label runs")
    ap.add_argument("--ablation-task", default="drawer-open-v3", help="n_eff ablation task ('' for none)")
    ap.add_argument("--neff", nargs="+", type=float, default=list(NEFF_GRID))
    ap.add_argument("--ablation-pairs", type=int,
                    help="preferences of the n_eff ablation's runs (default: --pairs; the paper's Fig. 3c: 50)")
    ap.add_argument("--no-stop-on-train", dest="stop_on_train", action="store_false",
                    help="leave out the PAWS arm with Eq. 3 on the training preferences")
    ap.add_argument("--package-defaults", action="store_true",
                    help="every algorithm at the package's defaults (PAWS: Eq. 3 on every preference), no "
                         "stopping-rule arm (implies --no-stop-on-train); for a new --out")
    ap.add_argument("--behaviour", default="checkpoints", choices=["checkpoints", "scripted"])
    ap.add_argument("--episodes-per-level", type=int, default=250)
    ap.add_argument("--segments", type=int, default=10000)
    ap.add_argument("--segment-len", type=int, help="steps a segment (default: the datasets' 64)")
    ap.add_argument("--scheme", default="sparse", choices=["sparse", "uniform"],
                    help="how the pairs are drawn: sparse (2n distinct segments, the paper's) or uniform")
    ap.add_argument("--preset", default="cpu", choices=PRESET_NAMES)
    ap.add_argument("--option", default="{}", help="JSON config overrides for every run")
    ap.add_argument("--algo-option", action="append", default=[], metavar="ALGO=JSON",
                    help="JSON config overrides for one algorithm's runs, over --option (repeatable; e.g. "
                         "paws='{\"target_neff\": 0.3}', the paper's on locomotion); recorded in the plan")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1,
                    help="runs side by side (with --ray and no --address: the local Ray's CPUs)")
    ap.add_argument("--ray", action="store_true", help="run every run as a Ray task (pip install -e .[cluster])")
    ap.add_argument("--address", help="with --ray: a running Ray cluster (default: a local Ray started here)")
    ap.add_argument("--out", type=Path, default=Path("experiments/repro"))
    ap.add_argument("--report-only", action="store_true", help="rewrite the table and plots from results.json")
    ap.add_argument("--page", type=Path, help="with --report-only, also write the summary between the page's "
                    "<!-- VIEW-results:begin/end --> lines, added at its end if it has none (make report)")
    ap.add_argument("--view", default=DEFAULT_VIEW,
                    help="the name of this command's tasks and algorithms as a table of --out's results: its page "
                         "blocks are VIEW-results and VIEW-returns and its table results-VIEW.md (the default view's: "
                         "results.md and the plots). Commands with other tasks or algorithms share one --out's plan, "
                         "data and finished runs, one at a time")
    args = ap.parse_args()
    if not VIEW_NAME.fullmatch(args.view):
        ap.error(f"--view {args.view!r}: lower-case letters, digits and dashes")
    from trainer.algos import ALGOS
    from trainer.service.sweep import ray_available

    if args.package_defaults:
        args.stop_on_train = False
    if args.page and not args.report_only:
        ap.error("--page goes with --report-only")
    if args.page and not args.page.is_file():
        ap.error(f"--page {args.page}: no such page")
    if args.address and not args.ray:
        ap.error("--address needs --ray")
    if args.ray and not ray_available():
        ap.error("--ray needs Ray: pip install -e .[cluster]")

    if not (args.algos or args.few_label_algos or args.ablation_task):
        ap.error("no runs: give --algos, --few-label-algos or --ablation-task")
    for algo in [*args.algos, *args.few_label_algos]:
        if algo not in ALGOS:
            ap.error(f"unknown algorithm {algo!r}; known: {', '.join(ALGOS)}")
    try:
        algo_options = parse_algo_options(args.algo_option, list(ALGOS))
    except ValueError as e:
        ap.error(str(e))
    args.out.mkdir(parents=True, exist_ok=True)
    if not args.report_only:  # held to the end: a second writer of results.json would lose rows
        lock = open(args.out / ".lock", "w")
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            ap.error(f"{args.out} is in use by another start of this command (it holds {args.out / '.lock'}); "
                     "wait for it to end, or give another --out")
    plan = Plan(args.out / "plan.json")
    results_file = args.out / "results.json"
    rows: list[dict] = json.loads(results_file.read_text()) if results_file.is_file() else []
    if args.report_only:
        if missing := missing_datasets(plan):
            ap.error(f"the store of PAWS_DATA_DIR does not hold {args.out / 'plan.json'}'s datasets "
                     f"{', '.join(missing)}, whose levels and digest the report shows: name the reproduction's "
                     "data folder (make report REPRO_DIR=...)")
        print(write(rows, args, plan, save_rows=False))
        done = {r["key"] for r in rows}
        print(to_go_text(rows, [k for k in matrix(args, rows) if k.id not in done], args.workers), file=sys.stderr)
        return

    settings = settings_of(args, algo_options)
    try:  # a plan of runs at the package's defaults is only resumed as one
        plan.check_settings({**settings.record(), **({"package_defaults": True} if args.package_defaults else {})})
    except ValueError as e:
        ap.error(f"{e} (another --out)")
    drop_label_free_twins(args, plan)
    keys = matrix(args, rows)
    done = {r["key"] for r in rows}
    where = (f"Ray at {args.address}" if args.address else "a local Ray") if args.ray else f"{args.workers} workers"
    print(f"{len(keys)} runs: {len(done & {k.id for k in keys})} finished before, "
          f"{sum(k.id not in done for k in keys)} to go on {where}", flush=True)
    t0 = time.monotonic()
    # Runs that wait for the stopping rule start once the rows finished here decide it.
    while left := [k for k in matrix(args, rows) if k.id not in {r["key"] for r in rows}]:
        if wait := waiting(left, rows, args):
            print(f"{len(wait)} runs of the n_eff ablation wait for the pre-registered stopping rule (they run "
                  "PAWS with the rule it picks)", flush=True)
        before = len(rows)
        if not (now := [k for k in left if k.id not in wait]):
            break
        run_keys(now, left, rows, args, plan, settings)
        if len(rows) == before:  # nothing finished (the pool stopped): do not start the same runs again
            break
    print(write(rows, args, plan))
    print(f"total {time.monotonic() - t0:.0f}s; wrote {args.out}/results.{{json,md}} and plots")


if __name__ == "__main__":
    main()
