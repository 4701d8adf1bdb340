"""`paws serve`, `paws worker` and `paws demo`: the labelling server, the trainer's job worker, and
the demo that puts a dataset, an oracle batch, a batch for you, the server and a worker together."""

from __future__ import annotations

import json
import logging
import os
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path
from typing import Annotated, Any, Optional

import typer

from cli import options as opt
from cli.common import CliError, progress
from storage import clips as clipstore
from storage import db, paths
from storage import jobs as jobstore
from storage import labels as store
from storage.batchspec import BatchSpec
from storage.datasets import get_dataset, list_datasets
from storage.labels import create_annotator, labeller_by_token, new_token
from storage.models import row_id


def check_listen(host: str, port: int) -> None:
    """CliError unless this process could listen on host:port now (an address of this machine or a
    name that resolves to one, a port not in use)."""
    try:
        family, kind, proto, _, addr = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)[0]
    except (socket.gaierror, UnicodeError) as e:
        raise CliError(f"--host {host!r}: not an address or a known host name ({e})") from None
    with socket.socket(family, kind, proto) as sock:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind(addr)
        except OSError as e:
            raise CliError(f"cannot listen on --host {host!r} --port {port}: {e.strerror or e}") from None


def serve_cmd(
    host: Annotated[Optional[str], typer.Option(help="Bind address (default 127.0.0.1, PAWS_HOST).")] = None,
    port: Annotated[Optional[int], typer.Option(help="Port (default 8000, PAWS_PORT).")] = None,
    workers: Annotated[int, typer.Option(help="Server processes sharing the port and the store (PAWS_DATABASE_URL: "
                                              "PostgreSQL for several; SQLite's single writer serves them too, "
                                              "one write at a time).", min=1, max=64)] = 1,
) -> None:
    """Run the labelling server (the API, clip files and pages)."""
    from server.app import serve
    from server.settings import Settings

    given: dict[str, Any] = {k: v for k, v in (("host", host), ("port", port)) if v is not None}
    settings = Settings(**given)  # validates: the port must be 1-65535
    check_listen(settings.host, settings.port)
    if not settings.admin_token:
        settings.admin_token = new_token()
        typer.echo(f"admin token (set PAWS_ADMIN_TOKEN to choose one): {settings.admin_token}")
    typer.echo(f"serving on http://{settings.host}:{settings.port}/label"
               + (f" with {workers} processes" if workers > 1 else ""))
    serve(settings, workers=workers)


def worker_cmd(
    kind: Annotated[Optional[list[str]], typer.Option(help="Job kinds to serve (default: all known).")] = None,
    poll: Annotated[float, typer.Option(help="Seconds between polls of an empty queue.", min=0.01, max=3600.0)] = 1.0,
    stale: Annotated[float, typer.Option(help="Seconds without a heartbeat after which a job's worker "
                                              "counts as dead and its job is re-queued.", min=1.0)] = 60.0,
) -> None:
    """Claim and run queued jobs (clip renders, training) until Ctrl-C."""
    from trainer.service.worker import HANDLERS, main_loop
    from trainer.sim.render import choose_backend, configure_gl

    unknown = [k for k in kind or [] if k not in HANDLERS]
    if unknown:
        raise typer.BadParameter(f"unknown job kind {unknown[0]!r}; known: {', '.join(HANDLERS)}",
                                 param_hint="--kind")
    logging.getLogger().setLevel(logging.INFO)
    configure_gl(choose_backend())
    main_loop(kind, poll_s=poll, stale_s=stale)


def _free_port(host: str, preferred: int) -> int:
    with socket.socket() as sock:
        try:
            sock.bind((host, preferred))
            return preferred
        except OSError:
            sock.bind((host, 0))
            return sock.getsockname()[1]


def _demo_annotator() -> str:
    """The demo annotator's token, kept in the data folder so that a rerun reuses it."""

    file = paths.data_dir() / "demo-annotator.json"
    with db.session() as s:
        if file.is_file():
            token = json.loads(file.read_text())["token"]
            if labeller_by_token(s, token) is not None:
                return token
        name = f"demo-{int(time.time())}"
        _, token = create_annotator(s, name)
    file.write_text(json.dumps({"name": name, "token": token}))
    file.chmod(0o600)
    return token


def _wait_healthy(url: str, proc: subprocess.Popen, timeout: float = 60.0) -> None:
    t0 = time.time()
    while time.time() - t0 < timeout:
        if proc.poll() is not None:
            raise RuntimeError(f"the server exited with status {proc.returncode}")
        try:
            with urllib.request.urlopen(url + "/api/health", timeout=2) as r:
                if r.status == 200:
                    return
        except OSError:
            time.sleep(0.3)
    raise RuntimeError(f"the server did not answer at {url} within {timeout:.0f} s")


DEMO_BATCH = "demo-human"
PROGRESS_EVERY_S = 3.0


def demo_batch(dataset_id: int, human_pairs: int) -> tuple[int, list[str]]:
    """The demo's human batch and what to say about it: the newest `demo-human` batch (its
    render queued again where a previous demo stopped mid-render), or a new one where there is none
    or every pair of the newest is labelled (`demo-human-2`, ... with the next seed)."""
    from trainer.labelling.batches import make_batch_here

    with db.session() as s:
        mine = [b for b in store.list_batches(s, dataset_id)
                if (b.name == DEMO_BATCH or b.name.startswith(DEMO_BATCH + "-"))
                and clipstore.batch_view(s, batch_id=row_id(b))]
        ds_segments = get_dataset(s, dataset_id).n_segments
    said: list[str] = []
    if mine:
        last = max(mine, key=row_id)
        batch_id = row_id(last)
        if last.done_pairs < last.n_pairs:
            with db.session() as s:  # a previous demo may have stopped mid-render
                if clipstore.clip_counts(s, batch_id=batch_id)["pending"]:
                    jobstore.enqueue(s, kind="render", payload={"batch_id": batch_id, "workers": None})
            return batch_id, [f"batch {batch_id} ({last.name}): {last.done_pairs} of {last.n_pairs} pairs labelled"]
        said.append(f"batch {batch_id} ({last.name}) is finished: all {last.n_pairs} pairs are labelled")
    seed = len(mine) + 1
    name = DEMO_BATCH if not mine else f"{DEMO_BATCH}-{seed}"
    try:
        batch, _ = make_batch_here(BatchSpec(dataset_id=dataset_id, n_pairs=min(human_pairs, ds_segments // 2),
                                             seed=seed, name=name))
    except ValueError as e:
        raise CliError(f"{' '.join(said)}; no new batch could be drawn ({e}): make one with "
                       f"`paws label batch --dataset {dataset_id} --pairs N --seed S`") from None
    batch_id = row_id(batch)
    said.append(f"{'made a new batch' if mine else 'made batch'} {batch_id} ({name}) of {batch.n_pairs} pairs "
                "for you to label")
    return batch_id, said


def render_progress(batch_id: int) -> tuple[str, bool]:
    """One line on the batch's clips (rendered / total, failed ones) and whether none is pending."""
    with db.session() as s:
        c = clipstore.clip_counts(s, batch_id=batch_id)
    total = sum(c.values())
    failed = f", {c['failed']} failed (see the worker log)" if c["failed"] else ""
    if not c["pending"]:
        return f"clips rendered: {c['rendered']}/{total}{failed}: all done", True
    return f"clips rendered: {c['rendered']}/{total}{failed}", False


def _stop(proc: subprocess.Popen, sig: int) -> None:
    if proc.poll() is None:
        proc.send_signal(sig)
    try:
        proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def run_demo(dataset_id: int, human_pairs: int, host: str, port: int) -> None:
    """Make or reuse the demo's human batch, start the server and a worker (clips, then the runs
    and videos of a comparison started on the compare page) as processes of their own, print the
    links, the render's progress every few seconds and, at Ctrl-C, one line."""
    batch_id, said = demo_batch(dataset_id, human_pairs)
    for line in said:
        typer.echo(line)
    token = _demo_annotator()
    port = _free_port(host, port)
    admin = os.environ.get("PAWS_ADMIN_TOKEN") or new_token()
    env = dict(os.environ, PAWS_HOST=host, PAWS_PORT=str(port), PAWS_ADMIN_TOKEN=admin,
               PAWS_DATA_DIR=str(paths.data_dir()))
    base = f"http://{host}:{port}"
    root = Path(__file__).resolve().parents[1]
    log_file = paths.data_dir() / "demo-worker.log"
    # Sessions of their own: Ctrl-C reaches this process only (not the server, the worker or its
    # render processes, whose tracebacks it printed), and this process stops them.
    server = subprocess.Popen([sys.executable, "-m", "uvicorn", "server.app:create_app", "--factory",
                               "--host", host, "--port", str(port), "--log-level", "warning"],
                              env=env, cwd=root, start_new_session=True)
    with log_file.open("ab") as log:
        worker = subprocess.Popen([sys.executable, "-m", "cli.main", "worker", "--kind", "render", "--kind", "train",
                                   "--kind", "video"], env=env, cwd=root, stdout=log, stderr=subprocess.STDOUT,
                                  start_new_session=True)
    try:
        _wait_healthy(base, server)
        typer.echo(f"admin token: {admin}")
        typer.echo("label pairs in your browser (Ctrl-C stops the server and the worker):")
        typer.echo(f"{base}/label?batch={batch_id}&token={token}")
        typer.echo(f"follow the labels and the runs on the dashboard: {base}/dashboard?token={admin}")
        typer.echo(f"then compare the methods on your labels: {base}/compare?token={admin}")
        typer.echo(f"worker log: {log_file}")
        done = False
        while True:
            if not done:
                line, done = render_progress(batch_id)
                typer.echo(line)
            for name, proc in (("server", server), ("worker", worker)):
                if proc.poll() is not None:
                    raise CliError(f"the {name} exited with status {proc.returncode}"
                                   + (f" (see {log_file})" if proc is worker else ""))
            time.sleep(PROGRESS_EVERY_S)
    except KeyboardInterrupt:
        signal.signal(signal.SIGINT, signal.SIG_IGN)  # a second Ctrl-C while stopping: no traceback
        typer.echo("stopped: the server and the worker are shut down")
    finally:  # SIGTERM, which every paws process takes as Ctrl-C (cli.main), whatever it inherited for SIGINT
        _stop(worker, signal.SIGTERM)
        _stop(server, signal.SIGTERM)


def demo_cmd(
    task: Annotated[str, typer.Option(help="Task for the demo dataset.")] = "door-open-v3",
    episodes_per_level: Annotated[int, opt.episodes_per_level()] = 10,
    segments: Annotated[int, opt.segments("Segments to sample.")] = 200,
    pairs: Annotated[int, opt.pairs("Oracle-labelled comparisons.")] = 50,
    human_pairs: Annotated[int, opt.pairs("Comparisons for you to label in the browser.")] = 20,
    serve: Annotated[bool, typer.Option(help="Start the label page (server and clip worker).")] = True,
    host: Annotated[str, typer.Option(help="Bind address for the label page.")] = "127.0.0.1",
    port: Annotated[int, opt.port("Port (a free one is taken if it is busy).")] = 8000,
) -> None:
    """The main job: a small dataset, an oracle batch and a batch for you to label in the browser.

    The links of the label page and the dashboard are printed, then the clips' render progress;
    run again once every pair is labelled, it makes a new batch. Ctrl-C stops the server and the
    worker."""
    try:
        _demo(task, episodes_per_level, segments, pairs, human_pairs, serve, host, port)
    except KeyboardInterrupt:
        typer.echo("stopped")
        raise typer.Exit(130) from None


def _demo(task: str, episodes_per_level: int, segments: int, pairs: int, human_pairs: int, serve: bool,
          host: str, port: int) -> None:
    from trainer.behaviour.datasets import create_dataset
    from trainer.labelling.oracle import label_oracle
    from trainer.labelling.teachers import TeacherConfig

    with db.session() as s:
        existing = [d for d in list_datasets(s) if d.task == task and d.source == "generated"]
    if existing:
        row = existing[0]
        typer.echo(f"using dataset {row.id} ({row.name})")
    else:
        bar, tick = progress(4 * episodes_per_level, f"rollouts {task}")
        with bar:
            row = create_dataset(task, episodes_per_level, segments, seed=0, progress=tick)
        typer.echo(f"created dataset {row.id} ({row.name})")
    dataset_id = row_id(row)
    r = label_oracle(dataset_id, min(pairs, row.n_segments // 2), TeacherConfig("expert"), seed=0)
    typer.echo(f"batch {r.batch_id}: {r.comparisons} comparisons labelled by {r.labeller}: {r.counts}")
    if not serve:
        typer.echo(str(r.batch_id))
        return
    run_demo(dataset_id, human_pairs, host, port)


def register(root: typer.Typer) -> None:
    root.command("serve")(serve_cmd)
    root.command("worker")(worker_cmd)
    root.command("demo")(demo_cmd)
