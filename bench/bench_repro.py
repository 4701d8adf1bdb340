"""Reproduction benchmark: success rates of PAWS (MLP, transformer), the state-level ablation, BC,
CPL and P-IQL at 50 and 500 oracle preferences over seeds, as in the paper's Tables 1 and 3.

    .venv/bin/python bench/bench_repro.py --tasks door-open-v3 drawer-open-v3 sweep-into-v3 \\
        --algos paws paws-state bc cpl --pairs 500 --seeds 0 1 2

Per task one dataset (4 behaviour levels); per (seed, pairs) one oracle batch drawn with that seed,
shared by every algorithm so they train on identical data. Independent runs go to a process pool
(all cores by default, one torch thread each). Writes, under --out: results.json (every run),
results.md (success %, mean +- 2 standard errors of the max smoothed curve, and of the last
value) and results.html (a plotly bar chart).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from storage.runspec import ALGO_NAMES


def one_run(spec: dict, pairs: int) -> dict:
    from trainer.service.pipeline import run_summary
    from trainer.service.train_job import train_in_process

    t0 = time.monotonic()
    run_id, _ = train_in_process(spec, echo=False)
    row = run_summary(run_id)
    row["wall_s"] = time.monotonic() - t0
    row["pairs"] = pairs
    return row


def mean_2se(xs: list[float]) -> tuple[float, float]:
    xs = [x for x in xs if x is not None and not math.isnan(x)]
    if not xs:
        return float("nan"), float("nan")
    m = sum(xs) / len(xs)
    if len(xs) < 2:
        return m, float("nan")
    sd = math.sqrt(sum((x - m) ** 2 for x in xs) / (len(xs) - 1))
    return m, 2 * sd / math.sqrt(len(xs))


def table(rows: list[dict], key: str) -> list[tuple[str, str, int, float, float, int]]:
    groups: dict[tuple[str, str, int], list[float]] = {}
    for r in rows:
        v = (r.get("summary") or {}).get(key)
        groups.setdefault((r["task"], r["algo"], r["pairs"]), []).append(v)
    return [(t, a, p, *mean_2se(v), len(v)) for (t, a, p), v in sorted(groups.items())]


def markdown(rows: list[dict], args: argparse.Namespace) -> str:
    out = [f"Command: `{' '.join(sys.argv)}`", "",
           "| task | algorithm | preferences | success max smoothed (%) | success last (%) | seeds |",
           "| --- | --- | ---: | ---: | ---: | ---: |"]
    last = {(t, a, p): (m, se) for t, a, p, m, se, _ in table(rows, "eval/success_rate/last")}
    for t, a, p, m, se, n in table(rows, "eval/success_rate/max_smoothed"):
        lm, lse = last[(t, a, p)]
        out.append(f"| {t} | {a} | {p} | {100 * m:.0f} ± {100 * se:.0f} | "
                   f"{100 * lm:.0f} ± {100 * lse:.0f} | {n} |")
    failed = [r for r in rows if r["status"] != "succeeded"]
    if failed:
        out += ["", f"{len(failed)} run(s) did not succeed: " +
                ", ".join(f"{r['name']} ({r['status']}: {r['error']})" for r in failed)]
    return "\n".join(out) + "\n"


def write_results(rows: list[dict], args: argparse.Namespace) -> str:
    (args.out / "results.json").write_text(json.dumps(rows, indent=2, default=str))
    md = markdown(rows, args)
    (args.out / "results.md").write_text(md)
    return md


def plot(rows: list[dict], path: Path) -> None:
    import plotly.graph_objects as go

    fig = go.Figure()
    data = table(rows, "eval/success_rate/max_smoothed")
    for algo in sorted({a for _, a, _, _, _, _ in data}):
        pts = [(f"{t} n={p}", m, se) for t, a, p, m, se, _ in data if a == algo]
        fig.add_bar(name=algo, x=[x for x, _, _ in pts], y=[100 * m for _, m, _ in pts],
                    error_y={"type": "data", "array": [100 * (0 if math.isnan(s) else s)
                                                       for _, _, s in pts]})
    fig.update_layout(barmode="group", yaxis_title="success % (max smoothed, ± 2 SE)")
    fig.write_html(path, include_plotlyjs=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--tasks", nargs="+", default=["door-open-v3", "drawer-open-v3", "sweep-into-v3"])
    ap.add_argument("--algos", nargs="+", default=list(ALGO_NAMES), choices=ALGO_NAMES)
    ap.add_argument("--pairs", nargs="+", type=int, default=[50, 500])
    ap.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    ap.add_argument("--episodes-per-level", type=int, default=50)
    ap.add_argument("--segments", type=int, default=2000)
    ap.add_argument("--preset", default="cpu", choices=["cpu", "paper"])
    ap.add_argument("--option", default="{}", help="JSON config overrides for every run")
    ap.add_argument("--workers", type=int, default=os.cpu_count())
    ap.add_argument("--out", type=Path, default=Path("bench/results"))
    ap.add_argument("--merge", nargs="+", type=Path, metavar="DIR",
                    help="Run nothing: combine the results.json of earlier --out folders into --out")
    args = ap.parse_args()
    if args.merge:
        rows = [r for d in args.merge for r in json.loads((d / "results.json").read_text())]
        args.out.mkdir(parents=True, exist_ok=True)
        print(write_results(rows, args))
        plot(rows, args.out / "results.html")
        return

    from storage import db
    from storage.datasets import list_datasets
    from storage.runspec import RunSpec
    from trainer.behaviour.datasets import create_dataset
    from trainer.labelling.oracle import label_oracle
    from trainer.labelling.teachers import TeacherConfig

    if 2 * max(args.pairs) > args.segments:
        ap.error(f"{max(args.pairs)} sparse pairs need at least {2 * max(args.pairs)} segments")
    threads = max(1, (os.cpu_count() or 1) // args.workers)
    specs = []
    for task in args.tasks:
        with db.session() as s:
            have = [d for d in list_datasets(s) if d.task == task and d.n_segments == args.segments
                    and d.n_episodes == 4 * args.episodes_per_level]
        ds = have[0] if have else create_dataset(task, args.episodes_per_level, args.segments, seed=0)
        for seed in args.seeds:
            for n in args.pairs:
                batch = label_oracle(ds.id, n, TeacherConfig("expert"), seed=seed).batch_id
                for algo in args.algos:
                    opts = json.loads(args.option)
                    opts.setdefault("runtime", {})["threads"] = threads
                    spec = RunSpec.make(dataset_id=ds.id, algo=algo, seed=seed, preset=args.preset,
                                        batch_id=batch, options=opts)
                    specs.append((spec.to_json(), n))
    print(f"{len(specs)} runs on {args.workers} workers x {threads} threads", flush=True)
    rows = []
    t0 = time.monotonic()
    args.out.mkdir(parents=True, exist_ok=True)
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        futures = [pool.submit(one_run, spec, n) for spec, n in specs]
        for f in as_completed(futures):
            r = f.result()
            rows.append(r)
            sm = (r.get("summary") or {}).get("eval/success_rate/max_smoothed")
            print(f"[{len(rows)}/{len(specs)}] {r['task']} {r['algo']} n={r['pairs']} s{r['seed']} "
                  f"{r['status']} success(max smoothed)={sm} in {r['wall_s']:.0f}s", flush=True)
            write_results(rows, args)  # after every run, so a cut-off benchmark keeps what finished
    md = write_results(rows, args)
    plot(rows, args.out / "results.html")
    print(md)
    print(f"total {time.monotonic() - t0:.0f}s; wrote {args.out}/results.{{json,md,html}}")


if __name__ == "__main__":
    main()
