"""A Ray node lost in the middle of a sweep.

A Ray cluster of two nodes on this machine (`devtools.raycluster`: a head and a node `node2`, 1 CPU
each, temporary folders and ports of their own, a token of their own), `paws sweep --address` of
four short BC runs on it (one task, seeds 0-3) with the label store a SQLite file of a fresh data
folder. Once a run on `node2` has logged `--kill-after` steps, every process of `node2` (its raylet,
its agents and the worker training the run) is killed with SIGKILL, as when its machine is lost.
The sweep goes on on the head: Ray runs the lost task again (`max_retries`) and the run resumes from
its last checkpoint. Then the same `paws sweep` is started again.

Counts: runs started and succeeded, the runs that were on the lost node with the step they were at
(the run's progress), the last step each had logged and the first it logged after the loss (past
0: resumed from its checkpoint, not started over), metric rows
stored twice for a (run, step, key), the rows of the sweep's results table and their statuses, the
runs the second start submitted, and the exit status of both starts. Prints one line of JSON;
`tests/faults/test_ray_node_lost.py` runs it and checks the counts.

    .venv/bin/python -m bench.faults_ray [--steps 1500] [--kill-after 300]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sqlite3
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path
from typing import Any, Optional

from devtools.raycluster import RayCluster
from devtools.scratch import scratch

ROOT = Path(__file__).resolve().parent.parent
EVERY = 50  # a metrics point and a checkpoint every 50 steps


def sweep_command(address: str, steps: int, seeds: int) -> list[str]:
    return ["nice", "-n", "10", sys.executable, "-m", "cli", "sweep", "--address", address, "--backend", "ray",
            "--name", "lost-node", "--tasks", "door-open-v3", "--algos", "bc",
            "--seeds", ",".join(str(s) for s in range(seeds)), "--pairs", "5",
            "--episodes-per-level", "2", "--segments", "20", "--behaviour", "scripted", "--horizon", "40",
            "--segment-len", "16", "--steps", str(steps), "--option", "policy.hidden=16",
            "--option", "policy.batch_segments=2", "--option", f"eval.every={EVERY}",
            "--option", "eval.episodes=1", "--option", "eval.horizon=5"]


def _store(data: Path) -> sqlite3.Connection:
    return sqlite3.connect(f"file:{data / 'paws.sqlite'}?mode=ro", uri=True, timeout=30)


def _rows(data: Path, sql: str, params: tuple = ()) -> list[tuple]:
    if not (data / "paws.sqlite").is_file():
        return []
    try:
        with _store(data) as c:
            return c.execute(sql, params).fetchall()
    except sqlite3.OperationalError:  # the tables are not made yet
        return []


def node_id(node_pids: list[int]) -> Optional[str]:
    """The Ray node id on the command line of a node's raylet."""
    for pid in node_pids:
        try:
            cmd = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if cmd and cmd[0].endswith(b"/raylet"):
            for arg in cmd:
                if arg.startswith(b"--node_id=") or arg.startswith(b"--node-id="):
                    return arg.split(b"=", 1)[1].decode()
    return None


def table_of(out: str) -> list[list[str]]:
    """The rows of the results table `paws sweep` prints (run, task, algo, seed, status, ...)."""
    return [line.split() for line in out.splitlines() if re.match(r"^\s*\d+\s+\S+\s+\S+\s+\d+\s+[a-z]+\s", line)]


def lose_a_node(steps: int = 1500, kill_after: int = 300, seeds: int = 4, timeout: float = 170.0) -> dict[str, Any]:
    """The scenario; returns its counts (see the module's docstring)."""
    with scratch("paws-faults-ray-") as work, RayCluster(head_cpus=1, nodes={"node2": 1}) as cluster:
        return _lose(cluster, work, steps, kill_after, seeds, timeout)


def _lose(cluster: RayCluster, work: Path, steps: int, kill_after: int, seeds: int, timeout: float) -> dict[str, Any]:
    t0 = time.monotonic()
    data = work / "paws-data"
    env = dict(cluster.env(), PAWS_DATA_DIR=str(data), MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    node2 = cluster.nodes["node2"]
    lost_node = node_id(node2.pids())
    cmd = sweep_command(cluster.address, steps, seeds)
    first_log = work / "sweep-1.log"
    with first_log.open("w") as err:
        proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=err, text=True)
    killed: list[int] = []
    on_lost: dict[int, dict[str, Any]] = {}  # run id -> where it was when the node went
    try:
        deadline = time.monotonic() + timeout
        while not on_lost:
            if proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"no run trained {kill_after} steps on node2 (node {lost_node}):\n"
                                   f"{first_log.read_text()[-3000:]}")
            for run_id, step, message in _rows(data, "SELECT r.id, r.step, j.message FROM run r JOIN job j "
                                                     "ON j.id = r.job_id WHERE r.status = 'running'"):
                if lost_node and message and lost_node in message and step >= kill_after:
                    on_lost[run_id] = {"step_at_loss": step, "pid": int(re.findall(r"pid (\d+)", message)[0])}
            time.sleep(0.2)
        # every run on node2 now (one CPU: one run), and the last metric row of each before the loss
        for run_id, step, message in _rows(data, "SELECT r.id, r.step, j.message FROM run r JOIN job j "
                                                 "ON j.id = r.job_id WHERE r.status = 'running'"):
            if message and lost_node in message and run_id not in on_lost:
                on_lost[run_id] = {"step_at_loss": step, "pid": int(re.findall(r"pid (\d+)", message)[0])}
        for run_id, step in _rows(data, "SELECT id, step FROM run"):
            if run_id in on_lost:
                on_lost[run_id]["step_at_loss"] = step
        last_row = {r: (_rows(data, "SELECT max(id) FROM metric WHERE run_id = ?", (r,))[0][0] or 0)
                    for r in on_lost}
        t_loss = time.monotonic()
        killed = node2.kill()
        for info in on_lost.values():  # the worker training the run, whatever its process group
            if info["pid"] not in killed:
                try:
                    os.kill(info["pid"], 9)
                    killed.append(info["pid"])
                except ProcessLookupError:
                    pass
        table, _ = proc.communicate(timeout=max(10.0, deadline - time.monotonic()))
        first_rc = proc.returncode
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    t_first = time.monotonic()
    second = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=timeout)
    t_second = time.monotonic()

    runs = _rows(data, "SELECT id, status, step, total_steps, started_at FROM run ORDER BY id")
    metric = _rows(data, "SELECT id, run_id, step, key FROM metric")
    by_point = Counter((r, step, key) for _, r, step, key in metric)
    resumed = []
    for run_id, info in on_lost.items():
        before = [step for i, r, step, _ in metric if r == run_id and i <= last_row[run_id]]
        after = [step for i, r, step, _ in metric if r == run_id and i > last_row[run_id]]
        resumed.append({"run": run_id, "step_at_loss": info["step_at_loss"],
                        "last_step_logged_before_loss": max(before) if before else None,
                        "first_step_logged_after_loss": min(after) if after else None})
    (work / "sweep-1.out").write_text(table)
    (work / "sweep-2.log").write_text(second.stderr + second.stdout)
    table_rows, second_rows = table_of(table), table_of(second.stdout)
    planned = len(json.loads((data / "sweeps" / "lost-node" / "plan.json").read_text())["runs"])
    said = re.findall(r"(\d+) runs: (\d+) succeeded before, (\d+) to run", second.stderr)
    return {
        "runs_planned": planned,
        "runs_started": sum(r[4] is not None for r in runs),
        "runs_succeeded": sum(r[1] == "succeeded" for r in runs),
        "runs_at_total_steps": sum(r[2] == r[3] == steps for r in runs),
        "runs_in_store": len(runs),
        "lost_node_processes_killed": len(killed),
        "runs_on_lost_node": resumed,
        "duplicated_metric_rows": sum(n - 1 for n in by_point.values() if n > 1),
        "metric_rows": len(metric),
        "table_rows": len(table_rows),
        "table_statuses": dict(Counter(row[4] for row in table_rows)),
        "first_start_rc": first_rc,
        "second_start_rc": second.returncode,
        "second_start_submitted": int(said[-1][2]) if said else None,
        "second_start_table_rows": len(second_rows),
        "second_start_statuses": dict(Counter(row[4] for row in second_rows)),
        "first_start_s": round(t_first - t0, 1),
        "loss_to_end_s": round(t_first - t_loss, 1),
        "second_start_s": round(t_second - t_first, 1),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=1500, help="policy steps of each run")
    ap.add_argument("--kill-after", type=int, default=300, help="steps a run on node2 has logged when it is lost")
    ap.add_argument("--seeds", type=int, default=4, help="runs of the sweep (one per seed)")
    a = ap.parse_args()
    print(json.dumps(lose_a_node(a.steps, a.kill_after, a.seeds)))


if __name__ == "__main__":
    main()
