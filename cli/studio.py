"""The labelling commands of `paws`: label batch, annotator create|list, serve, worker, and the demo
that puts them together. Registered on the CLI by `register(app, label_app)`."""

from __future__ import annotations

import json
import logging
import os
import socket
import subprocess
import sys
import threading
import time
import urllib.request
from pathlib import Path
from typing import Annotated, Optional

import typer
from pydantic import ValidationError
from sqlmodel import select

from storage import clips as clipstore
from storage import db, paths
from storage import jobs as jobstore
from storage import labels as store
from storage.datasets import get_dataset
from storage.db import MAX_INTEGER
from storage.labels import create_annotator, labeller_by_token, new_token
from storage.models import Labeller

log = logging.getLogger(__name__)
annotator_app = typer.Typer(help="Human annotators (each has a token for the label page).",
                            no_args_is_help=True)


def _bar(total: int, desc: str):
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="clip", file=sys.stderr, dynamic_ncols=True)


def create_human_batch(dataset_id: int, pairs: int, scheme: str = "sparse", seed: int = 0,
                       labels_per_pair: int = 1, camera: str = "default", size: int = 256,
                       fps: float = 20.0, fmt: str = "mp4", name: Optional[str] = None,
                       select: Optional[str] = None, from_labels: Optional[list[int]] = None,
                       members: int = 5, diversity: bool = False, instructions: Optional[str] = None,
                       gold_fraction: float = 0.0, min_viewing: bool = True):
    """A batch for the label page with its clip renders queued. Returns (batch, job). With
    `select`, its pairs are chosen here from the labels of the `from_labels` batches
    (`trainer.labelling.active`) and the batch records how. With `gold_fraction`, that share of
    its pairs are gold pairs (`trainer.labelling.gold`) at random places among the others."""
    from trainer.sim.render import ClipSpec, check_camera

    ClipSpec(camera=camera, size=size, fps=fps, fmt=fmt)  # validates
    store.check_instructions(instructions)
    n_gold = store.gold_count(pairs, gold_fraction)
    if n_gold and select is not None:
        raise ValueError("--gold-fraction goes with --scheme, not with --select")
    with db.session() as s:
        check_camera(get_dataset(s, dataset_id).task, camera)
        if from_labels and select is None:
            raise ValueError("--from-labels needs --select (uniform, disagreement or entropy)")
        if select is not None:
            record = store.selection_record(s, dataset_id=dataset_id, scheme=select, from_batches=from_labels or [],
                                            members=members, diversity=diversity, seed=seed)
    chosen = None
    gold_answers = None
    if n_gold:
        from trainer.labelling.gold import gold_batch_pairs

        mixed, gold_answers = gold_batch_pairs(dataset_id, pairs, scheme, seed, gold_fraction)
    if select is not None:
        from trainer.labelling.active import choose_pairs

        chosen = choose_pairs(dataset_id, pairs, record)
        scheme = select
    with db.session() as s:
        return clipstore.create_labelling_batch(
            s, dataset_id=dataset_id, n_pairs=pairs, scheme=scheme, seed=seed, name=name,
            labels_per_pair=labels_per_pair, camera=camera, size=size, fps=fps, fmt=fmt,
            pairs=mixed if n_gold else None if chosen is None else [(int(a), int(b)) for a, b in chosen.pairs],
            gold=gold_answers, min_viewing=min_viewing,
            selection=None if chosen is None else chosen.record, instructions=instructions)


def render_now(batch_id: int, workers: Optional[int] = None) -> dict:
    """Render a batch's pending clips in this process tree, with a progress bar."""
    from trainer.labelling.clips import render_batch

    bar = _bar(0, f"clips of batch {batch_id}")
    with bar:
        def tick(done: int, total: int) -> None:
            bar.total = total
            bar.n = done
            bar.refresh()
        return render_batch(batch_id, workers=workers, progress=tick)


def batch_ids(values: Optional[list[str]], option: str = "--from-labels") -> list[int]:
    """Batch ids from repeated options, each possibly comma-separated ("1,2" "3")."""
    out = []
    for part in (p.strip() for v in values or [] for p in v.split(",")):
        if not part.isdigit() or not 1 <= int(part) <= MAX_INTEGER:
            raise ValueError(f"{option} takes batch ids (1 to {MAX_INTEGER}), got {part!r}")
        out.append(int(part))
    return out


def label_batch_cmd(
    dataset: Annotated[int, typer.Option(help="Dataset id.", min=1, max=MAX_INTEGER)],
    pairs: Annotated[int, typer.Option(help="Number of comparisons.")],
    scheme: Annotated[str, typer.Option(help="sparse (each segment once) or uniform.")] = "sparse",
    labels_per_pair: Annotated[int, typer.Option(help="Human labels wanted per pair (>1 for agreement).")] = 1,
    seed: Annotated[int, typer.Option(help="Seed for pair sampling.", min=0, max=MAX_INTEGER)] = 0,
    camera: Annotated[str, typer.Option(help="Camera (default: corner for MetaWorld).")] = "default",
    size: Annotated[int, typer.Option(help="Clip size in pixels (multiple of 16).")] = 256,
    fps: Annotated[float, typer.Option(help="Clip playback frames per second.")] = 20.0,
    fmt: Annotated[str, typer.Option("--format", help="mp4 (H.264) or webm (VP9).")] = "mp4",
    wait: Annotated[bool, typer.Option(help="Render the clips here and now instead of by a worker.")] = False,
    select: Annotated[Optional[str], typer.Option(
        help="Choose the pairs from the labels so far instead of by --scheme: uniform (fresh pairs), "
             "disagreement (an ensemble's variance) or entropy (of its mean preference).")] = None,
    from_labels: Annotated[Optional[list[str]], typer.Option(
        help="Batches whose labels the ensemble learns from: repeat the option or give ids with "
             "commas (1,2,3).")] = None,
    members: Annotated[int, typer.Option(help="Ensemble members (bootstrap resamples of the labels).")] = 5,
    diversity: Annotated[bool, typer.Option(help="Pick the batch among the best-scored candidates by "
                                                 "k-center over segment features.")] = False,
    gold_fraction: Annotated[float, typer.Option(
        help="Share of the pairs that are gold pairs: an oracle teacher fixes their answer where it "
             "scores the two clips far apart; annotators cannot tell them from the others, and their "
             "answers measure each annotator (0 to 0.5).")] = 0.0,
    min_viewing: Annotated[bool, typer.Option(
        help="Accept an answer (not a skip) only once both clips have played through once: the page "
             "keeps the answer buttons off until then and the server checks the response time.")] = True,
    instructions: Annotated[Optional[str], typer.Option(
        help="The task statement shown to annotators above the clips and in the help (default: "
             "the task's own, e.g. door-open: open a door with a revolving joint by pulling its handle).")] = None,
) -> None:
    """Create a batch for human labelling and queue its clip renders; prints the batch id last."""
    batch, job = create_human_batch(dataset, pairs, scheme, seed, labels_per_pair, camera, size,
                                    fps, fmt, select=select, from_labels=batch_ids(from_labels), members=members,
                                    diversity=diversity, instructions=instructions, gold_fraction=gold_fraction,
                                    min_viewing=min_viewing)
    if wait:

        with db.session() as s:  # this process does the job's work: take it off the queue
            jobstore.request_cancel(s, job_id=job.id)
        r = render_now(batch.id)
        typer.echo(f"rendered {r['rendered']} clips, {r['failed']} failed")
    else:
        typer.echo(f"render job {job.id} queued; `paws worker` renders it")
    typer.echo(f"batch {batch.name}: {batch.n_pairs} comparisons")
    typer.echo(str(batch.id))


@annotator_app.command("create")
def annotator_create(name: Annotated[str, typer.Argument(help="A unique name.")]) -> None:
    """Create an annotator; prints its token last (shown once)."""

    with db.session() as s:
        row, token = create_annotator(s, name)
        typer.echo(f"annotator {row.name} (id {row.id}); label page: /label?token=<token>")
    typer.echo(token)


@annotator_app.command("list")
def annotator_list() -> None:
    """List human annotators."""


    with db.session() as s:
        rows = list(s.exec(select(Labeller).where(Labeller.kind == "human").order_by(Labeller.id)))
    typer.echo("\n".join(f"{r.id:>4}  {r.name}" for r in rows) or "no annotators")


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

    given = {k: v for k, v in (("host", host), ("port", port)) if v is not None}
    try:
        settings = Settings(**given)  # validates: the port must be 1-65535
    except ValidationError as e:
        raise ValueError("; ".join(f"--{err['loc'][0]} {err['input']!r}: {err['msg']}" for err in e.errors())) from None
    if not settings.admin_token:
        settings.admin_token = new_token()
        typer.echo(f"admin token (set PAWS_ADMIN_TOKEN to choose one): {settings.admin_token}")
    typer.echo(f"serving on http://{settings.host}:{settings.port}/label"
               + (f" with {workers} processes" if workers > 1 else ""))
    serve(settings, workers=workers)


def worker_cmd(
    kind: Annotated[Optional[list[str]], typer.Option(help="Job kinds to serve (default: all known).")] = None,
    poll: Annotated[float, typer.Option(help="Seconds between polls of an empty queue.")] = 1.0,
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


# --- the demo ----------------------------------------------------------------------------------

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


def run_demo(dataset_id: int, human_pairs: int, host: str, port: int) -> None:
    """Queue the demo's human batch (once), start the server and a worker, print the URL."""
    from trainer.service.worker import run_worker
    from trainer.sim.render import choose_backend, configure_gl

    configure_gl(choose_backend())
    with db.session() as s:
        batches = [b for b in store.list_batches(s, dataset_id)
                   if b.name == "demo-human" and clipstore.batch_view(s, batch_id=b.id)]
        ds_segments = s.get(store.Dataset, dataset_id).n_segments
    if batches:
        batch_id = batches[0].id
        with db.session() as s:  # a previous demo may have stopped mid-render
            if clipstore.clip_counts(s, batch_id=batch_id)["pending"]:

                jobstore.enqueue(s, kind="render", payload={"batch_id": batch_id, "workers": None})
    else:
        batch, _ = create_human_batch(dataset_id, min(human_pairs, ds_segments // 2), seed=1,
                                      name="demo-human")
        batch_id = batch.id
    token = _demo_annotator()
    port = _free_port(host, port)
    env = dict(os.environ, PAWS_HOST=host, PAWS_PORT=str(port),
               PAWS_ADMIN_TOKEN=os.environ.get("PAWS_ADMIN_TOKEN") or new_token(),
               PAWS_DATA_DIR=str(paths.data_dir()))
    base = f"http://{host}:{port}"
    server = subprocess.Popen([sys.executable, "-m", "uvicorn", "server.app:create_app", "--factory",
                               "--host", host, "--port", str(port), "--log-level", "warning"],
                              env=env, cwd=Path(__file__).resolve().parents[2])
    stop = threading.Event()
    try:
        _wait_healthy(base, server)
        typer.echo(f"admin token: {env['PAWS_ADMIN_TOKEN']}")
        typer.echo("label pairs in your browser (Ctrl-C stops the server and the worker):")
        typer.echo(f"{base}/label?batch={batch_id}&token={token}")
        run_worker(["render"], stop=stop)  # renders the batch's clips, first pairs first
    except KeyboardInterrupt:
        typer.echo("stopping")
    finally:
        stop.set()
        server.terminate()
        try:
            server.wait(timeout=10)
        except subprocess.TimeoutExpired:
            server.kill()


def register(app: typer.Typer, label_app: typer.Typer) -> None:
    label_app.command("batch")(label_batch_cmd)
    app.add_typer(annotator_app, name="annotator")
    app.command("serve")(serve_cmd)
    app.command("worker")(worker_cmd)
