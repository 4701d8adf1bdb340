"""A PAWS run's parts at the CPU defaults, this code against a baseline revision, alternating.

    .venv/bin/python -m bench.bench_policy_update [--dataset ID] [--baseline REV] [--threads 1]
        [--rounds 3] [--steps 200] [--run-steps 1000] [--parts update eval run]

Three measures, each in its own process, the baseline's and this tree's in turn (A B A B ...), so
that both see the same machine load:
- `update`: policy updates through the shared fitter's loop (`PolicyFitter.run`, evaluation off),
  as FLOP/s against a float32 matmul of the hidden layer's shape on the same threads (the figure of
  `bench_train_throughput`), timed in the same process in turns with them (20 updates, a quarter
  second of the matmul, and so on), so that both see the same load;
- `eval`: one evaluation point (`EvalConfig`'s 25 episodes of 250 steps) of a fresh policy;
- `run`: a whole PAWS run of `--run-steps` policy steps (advantage model, weights, policy,
  evaluations every half of it), wall time from the call to its return.

The baseline is `git archive REV` unpacked in a temporary folder with this file and
`bench_train_throughput.py` copied in; both
read the dataset from `PAWS_DATA_DIR` (a small one is made first without `--dataset`). Without
`--baseline` only this tree is measured. The update's figure is given per second of wall time
and per second of the process's CPU time: on a shared machine the second is the steadier.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from bench.record import report

ROOT = Path(__file__).resolve().parent.parent
PARTS = ("update", "eval", "run")
CHUNK = 20
"""Policy updates timed between two turns of the matmul."""
MEASURING = ("bench_policy_update.py", "bench_train_throughput.py")
"""The files that measure, copied into the baseline's tree so that both are measured alike."""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dataset", type=int, help="default: a door-open dataset of 400 segments and 200 oracle "
                    "pairs made in a temporary data folder")
    ap.add_argument("--baseline", help="a git revision to measure against, alternating")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--rounds", type=int, default=3, help="update measurements per tree")
    ap.add_argument("--eval-rounds", type=int, default=2)
    ap.add_argument("--run-rounds", type=int, default=1)
    ap.add_argument("--steps", type=int, default=200, help="policy updates timed per update measurement")
    ap.add_argument("--run-steps", type=int, default=1000)
    ap.add_argument("--parts", nargs="+", choices=PARTS, default=list(PARTS))
    ap.add_argument("--child", choices=PARTS, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        print(json.dumps(measure(args.child, args)), flush=True)
        return
    with tempfile.TemporaryDirectory() as tmp:
        if args.dataset is None:
            args.dataset = small_dataset(Path(tmp) / "paws-data")
        trees = {"this tree": ROOT}
        if args.baseline:
            trees = {f"baseline {args.baseline}": unpack(args.baseline, Path(tmp)), **trees}
        print(f"{args.threads} threads; load average {os.getloadavg()[0]:.2f} at the start", flush=True)
        results: dict[str, dict[str, list[dict[str, float]]]] = {name: {} for name in trees}
        rounds = {"update": args.rounds, "eval": args.eval_rounds, "run": args.run_rounds}
        for part in args.parts:
            for i in range(rounds[part]):
                for name, tree in trees.items():
                    r = child(tree, part, args)
                    results[name].setdefault(part, []).append(r)
                    print(f"{part:<6} round {i + 1} {name:<22} {describe(part, r)}; load {os.getloadavg()[0]:.2f}",
                          flush=True)
        summarise(results, args)


def small_dataset(folder: Path) -> int:
    """A door-open dataset (5 episodes a shipped level, 400 segments) with 200 expert-oracle pairs,
    in `folder`, which becomes PAWS_DATA_DIR for this process and its children."""
    os.environ["PAWS_DATA_DIR"] = str(folder)
    from trainer.behaviour.datasets import create_dataset
    from trainer.labelling.oracle import label_oracle
    from trainer.labelling.teachers import TeacherConfig

    dataset = create_dataset("door-open-v3", 5, 400, seed=0).id
    label_oracle(dataset, 200, TeacherConfig("expert"), seed=0)
    return dataset


def unpack(rev: str, tmp: Path) -> Path:
    """`git archive rev` in tmp/baseline, with this tree's measuring files (`MEASURING`) copied in."""
    dest = tmp / "baseline"
    dest.mkdir()
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", rev], check=True, capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(dest)], input=archive, check=True)
    for name in MEASURING:
        (dest / "bench" / name).write_bytes((ROOT / "bench" / name).read_bytes())
    return dest


def child(tree: Path, part: str, args: argparse.Namespace) -> dict[str, float]:
    cmd = [sys.executable, "-m", "bench.bench_policy_update", "--child", part, "--dataset", str(args.dataset),
           "--threads", str(args.threads), "--steps", str(args.steps), "--run-steps", str(args.run_steps)]
    env = dict(os.environ, PYTHONPATH=str(tree))
    out = subprocess.run(cmd, cwd=tree, env=env, check=True, capture_output=True, text=True).stdout
    return dict(json.loads(out.strip().splitlines()[-1]))


def describe(part: str, r: dict[str, float]) -> str:
    if part == "update":
        return (f"{r['steps_per_s']:.1f} steps/s, {r['flops'] / 1e9:.1f} GFLOP/s, peak {r['peak'] / 1e9:.1f}: "
                f"{r['flops'] / r['peak']:.2f} of the peak; per CPU second {r['cpu_flops'] / 1e9:.1f} against "
                f"{r['cpu_peak'] / 1e9:.1f}: {r['cpu_flops'] / r['cpu_peak']:.2f}")
    return f"{r['seconds']:.1f} s"


def summarise(results: dict[str, dict[str, list[dict[str, float]]]], args: argparse.Namespace) -> None:
    names = list(results)
    here = names[-1]
    for part in args.parts:
        for name in names:
            rs = results[name][part]
            if part == "update":
                frac = statistics.median(r["flops"] / r["peak"] for r in rs)
                cpu = statistics.median(r["cpu_flops"] / r["cpu_peak"] for r in rs)
                print(f"{name}: policy update at {frac:.2f} of the matmul peak in wall time, {cpu:.2f} in CPU time "
                      f"(medians of {len(rs)})")
            else:
                print(f"{name}: {part} {statistics.median(r['seconds'] for r in rs):.1f} s (median of {len(rs)})")
    rs = results[here].get("update")
    for clock, fkey, pkey in (("wall", "flops", "peak"), ("CPU", "cpu_flops", "cpu_peak")):
        if not rs:
            break
        mid = sorted(rs, key=lambda r: r[fkey] / r[pkey])[(len(rs) - 1) // 2]  # the median round
        flops, peak = mid[fkey], mid[pkey]
        report(f"PAWS policy update FLOP/s per {clock} second, {args.threads} thread(s), against the matmul peak",
               flops, peak, "FLOP/s", f"float32 matmul, {args.threads} thread(s), same process", goal=0.8,
               command=f"bench_policy_update.py --parts update --threads {args.threads} --steps {args.steps}")
    if len(names) < 2:
        return
    base = names[0]
    for part, unit in (("update", "steps/s"), ("eval", "s"), ("run", "s")):
        if part not in args.parts:
            continue
        key = "steps_per_s" if part == "update" else "seconds"
        new = statistics.median(r[key] for r in results[here][part])
        old = statistics.median(r[key] for r in results[base][part])
        faster = new / old if part == "update" else old / new
        print(f"speed-up, {part}: {faster:.2f}x ({base}: {old:.4g} {unit}, {here}: {new:.4g} {unit})", flush=True)


def measure(part: str, args: argparse.Namespace) -> dict[str, Any]:
    """One measurement in this process, on the trainer importable here (this tree's or the baseline's)."""
    import numpy as np

    from bench.bench_train_throughput import Matmul, train_flops_per_sample
    from trainer.algos import paws
    from trainer.learn import data as offline
    from trainer.learn.config import build
    from trainer.learn.evaluation import Evaluator
    from trainer.learn.metrics import Tracker
    from trainer.learn.policy import PolicyFitter, setup

    opts: dict[str, Any] = {"data": {"dataset_id": args.dataset}, "runtime": {"threads": args.threads}}
    if part == "run":
        opts.update(steps=args.run_steps, eval={"every": max(1, args.run_steps // 2)})
        cfg = build(paws.Config, opts)
        t0 = time.perf_counter()
        paws.train(cfg, Tracker())
        return {"seconds": time.perf_counter() - t0}
    cfg = build(paws.Config, opts)
    device = setup(cfg.runtime, cfg.seed)
    data = offline.load(cfg.data, cfg.seed)
    big = 10**9  # no evaluation inside the timed loop
    fitter = PolicyFitter(data, cfg.policy, dataclasses.replace(cfg.eval, every=big), cfg.runtime, Tracker(),
                          device, cfg.seed, big)
    if part == "eval":
        fitter._evaluator = Evaluator(data.task, cfg.eval, cfg.seed)  # the environments, not timed
        t0 = time.perf_counter()
        fitter.evaluate()
        return {"seconds": time.perf_counter() - t0}
    loss = fitter.weighted_mle_loss(np.ones(data.obs.shape[:2]))
    samples = cfg.policy.batch_segments * data.obs.shape[1]
    fitter.run(loss, 10, samples)  # warm-up
    matmul = Matmul(args.threads)
    chunks = max(1, args.steps // CHUNK)
    wall = cpu = 0.0
    for _ in range(chunks):  # the updates and the matmul in turn, under one load
        t0, c0 = time.perf_counter(), time.process_time()
        fitter.run(loss, fitter.step + CHUNK, samples)
        wall, cpu = wall + time.perf_counter() - t0, cpu + time.process_time() - c0
        matmul.time(0.25)
    steps = chunks * CHUNK
    per_step = samples * train_flops_per_sample(fitter.policy)
    return {"steps_per_s": steps / wall, "flops": per_step * steps / wall, "peak": matmul.flops / matmul.wall,
            "cpu_flops": per_step * steps / cpu, "cpu_peak": matmul.flops / matmul.cpu}


if __name__ == "__main__":
    main()
