"""`make bench`: every benchmark at a size that takes a few minutes in all, then one table of each
goal's figure, its raw reference from the same run and their ratio (`bench/out/bench.md`, with
the date and the machine). Each benchmark's own output goes to `bench/out/<name>.log`.

    .venv/bin/python -m bench.run_all [--only render generation store train policy memory]
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
OUT = HERE / "out"

# name -> the module (bench.<module>) and its arguments (a few minutes in all on 2 cores)
BENCHES = {
    "render": ["bench_render", "--clips", "16", "--first-pair"],
    "generation": ["bench_generation", "--episodes-per-level", "25", "--segments", "500"],
    "store": ["bench_store", "--configs", "sqlite:1", "--annotators", "50", "--pairs", "2000",
              "--seconds", "10", "--with-open-loop", "50", "--think", "2"],
    "train": ["bench_train_throughput", "--steps", "100", "--model-steps", "20", "--algos", "paws"],
    "policy": ["bench_policy_update", "--parts", "update", "--rounds", "3", "--steps", "200", "--threads", "1"],
    "memory": ["bench_memory", "--rounds", "2", "--threads", "1"],
}


def machine() -> str:
    cpu = platform.processor() or "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{cpu}, {os.cpu_count()} cores, {platform.system()} {platform.release()}, Python {platform.python_version()}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--only", nargs="+", choices=list(BENCHES), default=list(BENCHES))
    args = ap.parse_args()
    OUT.mkdir(exist_ok=True)
    rows: list[dict] = []
    failed: list[str] = []
    with tempfile.TemporaryDirectory() as d:
        record = Path(d) / "record.jsonl"
        env = dict(os.environ, PAWS_BENCH_RECORD=str(record))
        for name in args.only:
            module, *rest = BENCHES[name]
            t0 = time.perf_counter()
            with (OUT / f"{name}.log").open("w") as log:
                rc = subprocess.run([sys.executable, "-m", f"bench.{module}", *rest], env=env, stdout=log,
                                    stderr=subprocess.STDOUT, cwd=HERE.parent).returncode
            print(f"{name}: exit {rc} in {time.perf_counter() - t0:.0f} s (bench/out/{name}.log)", flush=True)
            if rc:
                failed.append(name)
        if record.exists():
            rows = [json.loads(x) for x in record.read_text().splitlines() if x.strip()]
    lines = [f"Measured {datetime.date.today().isoformat()} on {machine()} by `make bench`.", "",
             "| measure | figure | raw reference | ratio | goal | command |", "|---|---|---|---|---|---|"]
    for r in rows:
        goal = f">= {r['goal']:g}" if r["goal"] is not None else ""
        lines.append(f"| {r['measure']} | {r['figure']:,.4g} {r['unit']} | {r['reference']:,.4g} {r['unit']} "
                     f"({r['reference_name']}) | {r['ratio']:.2f} | {goal} | `{r['command']}` |")
    (OUT / "bench.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    if failed:
        raise SystemExit(f"benchmarks failed: {', '.join(failed)} (see their logs in bench/out)")


if __name__ == "__main__":
    main()
