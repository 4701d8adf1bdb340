"""Time to the first playable pair of `paws demo`: from starting the command on an empty data
folder until the label page's first request for pairs (`GET /api/label/next`, as the page asks)
returns a pair whose two clips the server serves, with the stages on the way; then the same for a
second start on the same folder (the dataset and the clips are reused). Prints one line per stage.

    .venv/bin/python -m bench.bench_demo [--task door-open-v3] [--timeout 900]
"""

from __future__ import annotations

import argparse
import os
import queue
import re
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Optional

import httpx

ROOT = Path(__file__).resolve().parents[1]
LINK = re.compile(r"(http://[^/\s]+)/label\?batch=(\d+)&token=(\S+)")
# what the demo prints at each stage, and the stage's name
STAGES = {"created dataset": "dataset created", "using dataset": "dataset reused",
          "comparisons labelled by": "oracle batch labelled", "admin token:": "server up"}


def first_playable(base: str, batch: int, token: str, deadline: float) -> Optional[float]:
    """Poll the label page's request for pairs until a pair comes back whose two clips are served;
    the monotonic time it did, or None by `deadline`."""
    h = {"Authorization": f"Bearer {token}"}
    with httpx.Client(base_url=base, timeout=10) as c:
        while time.monotonic() < deadline:
            r = c.get("/api/label/next", params={"batch": batch, "n": 2}, headers=h)
            if r.status_code == 200 and r.json()["state"] == "ok":
                pair = r.json()["comparisons"][0]
                if all(c.get(pair[side]["url"], headers=h).status_code == 200 for side in ("left", "right")):
                    return time.monotonic()
            time.sleep(0.1)
    return None


def one_start(data: Path, task: str, timeout: float) -> dict[str, float]:
    """Start `paws demo` on `data`, time its stages and its first playable pair, then stop it."""
    env = dict(os.environ, PAWS_DATA_DIR=str(data), MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    t0 = time.monotonic()
    with socket.socket() as free:
        free.bind(("127.0.0.1", 0))
        port = free.getsockname()[1]
    proc = subprocess.Popen([sys.executable, "-m", "cli.main", "demo", "--task", task, "--port", str(port)],
                            cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                            start_new_session=True,  # and Ctrl-C reaches it where this runs with SIGINT ignored
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    lines: queue.Queue[tuple[float, str]] = queue.Queue()
    threading.Thread(target=lambda: [lines.put((time.monotonic(), ln)) for ln in proc.stdout or []],
                     daemon=True).start()
    times: dict[str, float] = {}
    try:
        deadline = t0 + timeout
        while time.monotonic() < deadline:
            try:
                t, line = lines.get(timeout=1)
            except queue.Empty:
                if proc.poll() is not None:
                    raise SystemExit(f"error: paws demo exited with status {proc.returncode}") from None
                continue
            for marker, stage in STAGES.items():
                if marker in line:
                    times[stage] = t - t0
            link = LINK.search(line)
            if link:
                done = first_playable(link.group(1), int(link.group(2)), link.group(3), deadline)
                if done is None:
                    raise SystemExit(f"error: no playable pair within {timeout:g} s")
                times["first playable pair"] = done - t0
                return times
        raise SystemExit(f"error: the demo printed no label link within {timeout:g} s")
    finally:
        os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--task", default="door-open-v3")
    ap.add_argument("--timeout", type=float, default=900.0, help="seconds a start may take")
    args = ap.parse_args()
    print(f"paws demo --task {args.task}, load average at start {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores",
          flush=True)
    with tempfile.TemporaryDirectory(prefix="paws-bench-demo-") as tmp:
        for start in ("first start, empty data folder", "second start, same folder"):
            times = one_start(Path(tmp) / "data", args.task, args.timeout)
            print(f"{start}: " + ", ".join(f"{k} {v:.1f} s" for k, v in times.items()), flush=True)


if __name__ == "__main__":
    main()
