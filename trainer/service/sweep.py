"""Sweeps: many ordinary training runs over tasks x algorithms x seeds x preference counts, made
once, run side by side (local processes, or Ray tasks on one machine or a cluster) and resumed.

What a sweep needs is made like any other run's inputs and found again on the next start:
`prepare` makes one dataset per task, one oracle batch per (task, pairs, seed) and one run row per
key (`train_job.create_local_run`), recording their ids in a `Plan` (plan.json) as soon as they
exist. Started again, a sweep skips succeeded runs, resumes unfinished ones from their last
checkpoint (`train_job.execute`) and, with `retry_failed`, makes a fresh run for a failed one.
`experiments.repro` (the reproduction) is a sweep with a results table of its own.

Where the runs go:
- `run_in_processes`: a spawned process pool on this machine (the default without Ray);
- `run_on_ray`: one Ray task per run with `num_cpus` = the run's torch threads, on a Ray started
  for the sweep (`address=None`) or a running cluster (`address="ray://..."` or `"auto"`). A task
  whose node or worker dies is retried by Ray (`max_retries`) and resumes from the run's checkpoint.

How a run's data reaches a node (`data=`):
- `"shared"`: every node mounts the data folder at the driver's path (an NFS or cloud mount of
  PAWS_DATA_DIR): nothing is copied.
- `"ship"`: each dataset folder (metadata.json, rollouts.npz, segments.npz) is put into the Ray
  object store once and written into the node's own data folder (`node_data_dir`) by the first run
  that needs it there; the run folder (config, checkpoints, metrics.jsonl, summary) travels to the
  node with the run and back to the driver's data folder when it ends.
Either way every task writes to the driver's label store (`paths.database_url()`: labels, run
status and metrics, what the dashboard shows live): with PostgreSQL (`PAWS_DATABASE_URL`) the
nodes reach it over the network and need no shared filesystem at all; a SQLite store is a file,
which a node opens at the driver's path (one machine, or a mount of that file's folder).
"""

from __future__ import annotations

import io
import json
import logging
import math
import multiprocessing as mp
import os
import shutil
import signal
import tarfile
import time
import uuid
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Optional

from sqlmodel import Session

from storage import db, paths
from storage import jobs as jobstore
from storage import labels as store
from storage import runs as runstore
from storage.datasets import dataset_folder, get_dataset, list_datasets
from storage.models import row_id
from storage.runspec import RunSpec
from trainer.behaviour.datasets import create_dataset
from trainer.labelling.oracle import label_oracle
from trainer.labelling.teachers import TeacherConfig
from trainer.learn.config import merge
from trainer.service.heartbeat import beating
from trainer.service.outage import note
from trainer.service.pipeline import run_summary
from trainer.service.train_job import JobLost, create_local_run, in_store, resolve, run_local, take_over

log = logging.getLogger(__name__)

INSTALL_RAY = 'pip install "paws-studio[cluster]"'  # as a wheel user types it (in a checkout: pip install -e ".[cluster]")
DATA_MODES = ("shared", "ship")
DATASET_FILES = ("metadata.json", "rollouts.npz", "segments.npz")


@dataclass(frozen=True)
class RunKey:
    """One run of a sweep: what it trains on and how."""

    task: str
    algo: str
    pairs: int
    seed: int
    variant: str = "default"  # default | stop=train | neff=0.3 | oracle=advantage ...
    options: dict[str, Any] = field(default_factory=dict, compare=False, hash=False)

    @property
    def id(self) -> str:
        return f"{self.task}/{self.algo}/n{self.pairs}/s{self.seed}/{self.variant}"

    @property
    def teacher(self) -> str:
        return self.variant.removeprefix("oracle=") if self.variant.startswith("oracle=") else "expert"


def grid(tasks: Iterable[str], algos: Iterable[str], seeds: Iterable[int],
         pairs: Iterable[int]) -> list[RunKey]:
    """tasks x algos x seeds x pairs, seed by seed (a sweep cut off early has whole seeds)."""
    return [RunKey(t, a, n, s) for s in seeds for n in pairs for t in tasks for a in algos]


@dataclass(frozen=True)
class Settings:
    """How a sweep's datasets and runs are made; a plan is only resumed with the same settings."""

    episodes_per_level: int = 25
    segments: int = 1000
    behaviour: str = "auto"
    horizon: Optional[int] = None
    """Episode length (None: the dataset default)."""
    segment_len: Optional[int] = None
    """Segment length T (None: the dataset default)."""
    scheme: str = "sparse"
    """How a batch's pairs are drawn (`storage.pairs.SCHEMES`): sparse (2n distinct segments, the
    paper's) or uniform (any two, for more pairs than half the segments)."""
    preset: str = "cpu"
    options: dict[str, Any] = field(default_factory=dict)
    """Config overrides for every run."""
    algo_options: dict[str, dict[str, Any]] = field(default_factory=dict)
    """Config overrides for one algorithm's runs, over `options`."""
    threads: int = 1
    """torch threads a run (runs go side by side; one thread a run is reproducible bit for bit)."""

    def record(self) -> dict[str, Any]:
        """What plan.json keeps (the keys the reproduction's plans have always had, and the rest when set)."""
        out: dict[str, Any] = {"behaviour": self.behaviour, "episodes_per_level": self.episodes_per_level,
                               "segments": self.segments, "preset": self.preset, "option": self.options}
        for k in ("horizon", "segment_len"):
            if getattr(self, k) is not None:
                out[k] = getattr(self, k)
        if self.algo_options:
            out["algo_options"] = self.algo_options
        if self.scheme != "sparse":
            out["scheme"] = self.scheme
        if self.threads != 1:
            out["threads"] = self.threads
        return out

    def run_options(self, key: RunKey) -> dict[str, Any]:
        opts = merge(merge(self.options, self.algo_options.get(key.algo, {})), key.options)
        opts.setdefault("runtime", {})["threads"] = self.threads
        return opts


class Plan:
    """plan.json: what exists in the store for this sweep (datasets, batches, run ids)."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self.data: dict[str, dict] = json.loads(self.path.read_text()) if self.path.is_file() else {}
        for k in ("datasets", "batches", "runs"):
            self.data.setdefault(k, {})

    def check_settings(self, settings: dict[str, Any]) -> None:
        """Keep the settings of a new plan; refuse to resume one made with other settings."""
        if self.data.setdefault("settings", settings) != settings:
            raise ValueError(f"{self.path} holds a sweep made with {self.data['settings']}, not {settings}; "
                             "give another name or the same settings")
        self.save()

    def save(self) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_suffix(".tmp")
        tmp.write_text(json.dumps(self.data, indent=1, sort_keys=True))
        os.replace(tmp, self.path)


def copy_batch(batch_id: int, teacher: str) -> int:
    """A new batch with the same comparisons as `batch_id`, for another teacher to answer."""
    with db.session() as s:
        src = store.get_batch(s, batch_id)
        pairs = [(c.seg_1, c.seg_2) for c in store.comparisons(s, batch_id)]
        return row_id(store.create_batch(s, dataset_id=src.dataset_id, pairs=pairs, scheme=src.scheme,
                                         seed=src.seed, name=f"{src.name}-{teacher}"))


def prepare(keys: list[RunKey], settings: Settings, plan: Plan, *,
            retry_failed: bool = False) -> dict[str, int]:
    """Datasets, oracle batches and run rows for every key (made once, found again on resume);
    returns key id -> run id. With `retry_failed`, a key whose run failed or was cancelled gets a
    fresh run (the old one stays in the store)."""

    for key in keys:  # every run's options checked before anything is made
        RunSpec.make(dataset_id=1, algo=key.algo, seed=key.seed, preset=settings.preset,
                     options=settings.run_options(key))
    shape = {k: v for k in ("horizon", "segment_len") if (v := getattr(settings, k)) is not None}
    with db.session() as s:  # a store that lost what the plan names (a new data folder): make it again
        have_ds = {d.id: d.task for d in list_datasets(s)}
        have_runs = {r.id: r.status for r in runstore.list_runs(s, limit=10**9)}
    for task in sorted({k.task for k in keys}):
        if have_ds.get(plan.data["datasets"].get(task)) != task:
            ds = create_dataset(task, settings.episodes_per_level, settings.segments, seed=0,
                                behaviour=settings.behaviour, **shape)
            plan.data["datasets"][task] = ds.id
            for part in ("runs", "batches"):  # what the plan knew of the old dataset is gone with it
                plan.data[part] = {k: v for k, v in plan.data[part].items() if not k.startswith(f"{task}/")}
            plan.save()
    run_ids: dict[str, int] = {}
    labelled: set[str] = set()
    for key in sorted(keys, key=lambda k: k.teacher != "expert"):  # expert batches first
        ds_id = plan.data["datasets"][key.task]
        expert_key = f"{key.task}/n{key.pairs}/s{key.seed}"
        batch_key = expert_key + ("" if key.teacher == "expert" else f"/{key.teacher}")
        if batch_key not in labelled:
            # The same batch is found again and nothing is labelled twice, so this is cheap on
            # resume. Another teacher answers a copy of the expert batch's pairs, in a batch of its own.
            batch_id = None
            if key.teacher != "expert":
                batch_id = plan.data["batches"].get(batch_key, {}).get("batch_id")
                with db.session() as s:  # a copy this store holds, of this dataset (else copy again)
                    if batch_id not in {b.id for b in store.list_batches(s, ds_id)}:
                        batch_id = None
                batch_id = batch_id or copy_batch(plan.data["batches"][expert_key]["batch_id"], key.teacher)
            lab = label_oracle(ds_id, key.pairs, TeacherConfig(key.teacher), seed=key.seed, scheme=settings.scheme,
                               batch_id=batch_id)
            labelled.add(batch_key)
            plan.data["batches"][batch_key] = {"batch_id": lab.batch_id, "ties": lab.ties, "labeller": lab.labeller}
            plan.save()
        run_id: Optional[int] = plan.data["runs"].get(key.id)
        spec = RunSpec.make(dataset_id=ds_id, algo=key.algo, seed=key.seed, preset=settings.preset,
                            batch_id=plan.data["batches"][batch_key]["batch_id"],
                            options=settings.run_options(key))
        stale = run_id is None or run_id not in have_runs
        if run_id is not None and not stale and have_runs[run_id] == "queued":
            stale = replace_if_changed(run_id, spec.to_json())
        if run_id is None or stale or (retry_failed and have_runs[run_id] in ("failed", "cancelled")):
            run_id = create_local_run(spec.to_json())
            plan.data["runs"][key.id] = run_id
            plan.save()
        run_ids[key.id] = run_id
    return run_ids


def replace_if_changed(run_id: int, spec: dict[str, Any]) -> bool:
    """A run that never started, made from another spec than the sweep's now (its options were
    changed since): cancel it and its held job so a fresh run takes its key. Returns whether it
    was cancelled."""
    with db.session() as s:
        row = runstore.get_run(s, run_id)
        if json.loads(row.config_json) == json.loads(json.dumps(spec)):
            return False
        if row.job_id is not None:
            jobstore.fail(s, job_id=row.job_id, error="the sweep's spec for this run changed")
        runstore.finish_run(s, run_id, "cancelled", error="the sweep's spec for this run changed before it started")
    log.info("run %s: its spec changed before it started; a fresh run replaces it", run_id)
    return True


def statuses(run_ids: Iterable[int]) -> dict[int, str]:
    with db.session() as s:
        return {i: runstore.get_run(s, i).status for i in run_ids}


def threads_of(run_id: int) -> int:
    """The torch threads the run's resolved config asks for: the CPUs its Ray task reserves."""
    with db.session() as s:
        spec = json.loads(runstore.get_run(s, run_id).config_json)
    return max(1, int(resolve(spec)[1].runtime.threads))


# A sweep's runs wait (in the pool's or Ray's queue) with the jobs this process holds for them:
# it heartbeats them all, so a worker's recovery never takes a waiting run for a dead one.
PENDING_HEARTBEAT_S = 5.0


@contextmanager
def holding(run_ids: Iterable[int]) -> Iterator[None]:
    """Heartbeat the held jobs of `run_ids` while the block runs (a run's own process beats too)."""
    ids = list(run_ids)

    def beat_all() -> None:
        with db.session() as s:
            jobstore.heartbeat_all(s, runstore.job_ids(s, ids))

    def beat() -> None:  # through an outage of the store: said once, tried again at the next beat
        note(beat_all, "the sweep's heartbeat of its waiting runs")

    with beating(beat, PENDING_HEARTBEAT_S):
        yield


# --- running a run where it lands --------------------------------------------------------------

def die_with_parent() -> None:
    """A worker stops when the sweep process is killed (Linux's parent-death signal) instead of
    training on unseen; its run resumes from its checkpoint on the next start."""
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except OSError:
        pass


def execute_run(run_id: int) -> Optional[dict[str, Any]]:
    """Train (or resume) one run to its end, heartbeating and ending the job held for it; its
    summary row with `wall_s` (NaN for a run that had ended before: none of its time was spent
    here), or None when another process took the run over (it reports the run, not this one)."""
    with db.session() as s:
        ended_before = runstore.get_run(s, run_id).status in runstore.FINAL
    t0 = time.monotonic()
    try:
        run_local(run_id)
    except JobLost as e:
        log.warning("%s", e)
        return None
    row = run_summary(run_id)
    row["wall_s"] = math.nan if ended_before else time.monotonic() - t0
    return row


def pack(folder: Path) -> bytes:
    """A folder as an uncompressed tar in memory (its arrays are compressed already)."""
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w") as tar:
        tar.add(folder, arcname=".")
    return buf.getvalue()


def unpack(blob: bytes, folder: Path) -> None:
    """Write a `pack`ed folder to `folder` (made or overwritten file by file)."""
    folder.mkdir(parents=True, exist_ok=True)
    with tarfile.open(fileobj=io.BytesIO(blob), mode="r") as tar:
        tar.extractall(folder, filter="data")


def place_dataset(blob: bytes, rel_path: str, data_dir: Path) -> bool:
    """Put a shipped dataset folder at `data_dir/rel_path` unless a complete one is there (dataset
    folders never change once registered); returns whether it was written."""
    final = data_dir / rel_path
    if all((final / f).is_file() for f in DATASET_FILES):
        return False
    stage = data_dir / "tmp" / f"ship-{uuid.uuid4().hex}"
    try:
        unpack(blob, stage)
        final.parent.mkdir(parents=True, exist_ok=True)
        try:
            os.replace(stage, final)  # one rename: a node never sees half a dataset
        except OSError:  # another run on this node placed it first
            if not all((final / f).is_file() for f in DATASET_FILES):
                raise
    finally:
        shutil.rmtree(stage, ignore_errors=True)
    return True


def dataset_blob(dataset_id: int) -> tuple[str, bytes]:
    """A dataset folder's files and its path relative to the data folder, to ship to a node."""
    with db.session() as s:
        ds = get_dataset(s, dataset_id)
    folder = dataset_folder(ds)
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w") as tar:
        for name in DATASET_FILES:
            tar.add(folder / name, arcname=name)
    return ds.path, buf.getvalue()


def run_task(run_id: int, data_dir: str, store_url: str, shipped: Optional[dict[str, Any]] = None,
             dataset: Optional[bytes] = None) -> Optional[dict[str, Any]]:
    """The body of a run's Ray task, on whichever node it lands: use the data folder (the driver's,
    mounted, or the node's own with the shipped dataset and run folder placed in it) and the
    driver's store, train or resume the run, and return its summary row (with the run folder
    when it was shipped)."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    here = Path(data_dir)
    paths.configure(here, store_url)
    if shipped is not None:
        placed = place_dataset(dataset or b"", shipped["dataset_path"], here)
        folder = here / shipped["run_folder"]
        if not (folder / "config.json").is_file():  # a retry on the same node keeps its checkpoints
            unpack(shipped["run"], folder)
        log.info("run %s on %s: dataset %s", run_id, here, "placed" if placed else "already there")
    say_where(run_id)
    row = execute_run(run_id)
    if row is None:
        return None
    row["node"] = os.uname().nodename
    if shipped is not None:
        row["run_blob"] = pack(here / row["folder"])
    return row


def say_where(run_id: int) -> None:
    """The Ray node and the process a run's task trains in, as its job's message (what the
    dashboard shows of a job); the message stays until the next attempt says where it is."""
    import ray  # in a Ray task: Ray is there

    where = f"on Ray node {ray.get_runtime_context().get_node_id()}, pid {os.getpid()}"

    def say(s: Session) -> None:
        job_id = runstore.get_run(s, run_id).job_id
        if job_id is not None:
            jobstore.heartbeat(s, job_id=job_id, message=where)
    in_store(say, f"run {run_id}")


def run_in_processes(run_ids: list[int], workers: int,
                     on_done: Callable[[int, dict[str, Any]], None]) -> None:
    """Every run on a pool of spawned processes on this machine; `on_done` for each that ended
    here (not for one another process took over)."""
    # spawn, not fork: the parent may have run torch (an oracle) and a forked child can hang in
    # its thread pool before its first step
    with holding(run_ids), ProcessPoolExecutor(max_workers=max(1, workers), mp_context=mp.get_context("spawn"),
                                               initializer=die_with_parent) as pool:
        futures = {pool.submit(execute_run, r): r for r in run_ids}
        for f in as_completed(futures):
            if (row := f.result()) is not None:
                on_done(futures[f], row)


def ray_available() -> bool:
    try:
        import ray  # noqa: F401
    except ImportError:
        return False
    return True


def run_on_ray(run_ids: list[int], on_done: Callable[[int, dict[str, Any]], None], *,
               address: Optional[str] = None, num_cpus: Optional[int] = None, max_retries: int = 3,
               data: str = "shared", node_data_dir: Optional[str] = None,
               node_database_url: Optional[str] = None) -> None:
    """Every run as a Ray task (`num_cpus` = its threads) on a Ray started here (`address=None`,
    with `num_cpus` CPUs, default all) or the cluster at `address`; Ray retries a task whose worker
    or node died up to `max_retries` times and the run resumes from its checkpoint. Ray is shut
    down (a Ray started here stops) when every run has ended. The tasks use the driver's store
    (`paths.database_url()`), or `node_database_url` where the nodes reach it by another address."""
    import ray

    if data not in DATA_MODES:
        raise ValueError(f"unknown data mode {data!r}; known: {', '.join(DATA_MODES)}")
    driver_dir = paths.data_dir()
    store_url = node_database_url or paths.database_url()
    started = not ray.is_initialized()
    if started:
        ray.init(address=address, num_cpus=num_cpus if address is None else None,
                 include_dashboard=False, log_to_driver=False)
    try:
        task = ray.remote(run_task)
        refs: dict[Any, int] = {}
        blobs: dict[int, tuple[str, Any]] = {}  # dataset id -> (path, object ref): put once
        for run_id in run_ids:
            shipped, dataset = None, None
            if data == "ship":
                with db.session() as s:
                    row = runstore.get_run(s, run_id)
                    ds_id, folder = row.dataset_id, row.folder
                if ds_id not in blobs:
                    rel, blob = dataset_blob(ds_id)
                    blobs[ds_id] = (rel, ray.put(blob))
                # the dataset's ref is a top-level argument: Ray hands the task its bytes, read
                # once per node from the object store
                shipped = {"dataset_path": blobs[ds_id][0], "run_folder": folder, "run": pack(driver_dir / folder)}
                dataset = blobs[ds_id][1]
            where = str(driver_dir) if data == "shared" else (node_data_dir or os.environ.get(
                "PAWS_DATA_DIR") or str(paths.DEFAULT_DATA_DIR.resolve()))
            ref = task.options(num_cpus=threads_of(run_id), max_retries=max_retries,
                               retry_exceptions=False).remote(run_id, where, store_url, shipped, dataset)
            refs[ref] = run_id
        pending = list(refs)
        with holding(run_ids):
            _collect(ray, pending, refs, driver_dir, on_done)
    finally:
        if started:
            ray.shutdown()


def _collect(ray: Any, pending: list[Any], refs: dict[Any, int], driver_dir: Path,
             on_done: Callable[[int, dict[str, Any]], None]) -> None:
    while pending:
        done, pending = ray.wait(pending, num_returns=1)
        run_id = refs[done[0]]
        try:
            row = ray.get(done[0])
        except Exception as e:  # noqa: BLE001 - out of retries, or a failure outside training
            give_up(run_id, f"{type(e).__name__}: {e}")
            row = dict(run_summary(run_id), wall_s=float("nan"))
        if row is None:  # taken over by another process
            continue
        blob = row.pop("run_blob", None)
        if blob is not None:
            unpack(blob, driver_dir / row["folder"])
        on_done(run_id, row)


def give_up(run_id: int, error: str) -> None:
    """A run whose task Ray gave up on (out of retries) fails, with its held job."""
    with db.session() as s:
        row = runstore.get_run(s, run_id)
        if row.status not in runstore.FINAL:
            runstore.finish_run(s, run_id, "failed", error=error[:4000])
        if row.job_id is not None:
            jobstore.fail(s, job_id=row.job_id, error=error)


def key_row(key: RunKey, row: dict[str, Any]) -> dict[str, Any]:
    """A results row: the run's summary row with the key's fields."""
    return {**row, **{k: v for k, v in asdict(key).items() if k != "options"}, "key": key.id}


def metric_text(value: Optional[float]) -> str:
    """A run's summary number for a progress line: four significant digits, "-" when missing."""
    return "-" if value is None else f"{value:.4g}"


def sweep(keys: list[RunKey], settings: Settings, plan: Plan, *, backend: str = "auto",
          address: Optional[str] = None, num_cpus: Optional[int] = None, workers: Optional[int] = None,
          max_retries: int = 3, data: str = "shared", node_data_dir: Optional[str] = None,
          node_database_url: Optional[str] = None, echo: Callable[[str], None] = print) -> dict[str, Any]:
    """Prepare every key, then run those whose run has not succeeded (`backend`: ray, processes
    or auto = ray when installed). Returns {"backend", "submitted": key ids, "rows": every key's
    summary row, in key order}."""
    if backend not in ("auto", "ray", "processes"):
        raise ValueError(f"unknown backend {backend!r}; known: auto, ray, processes")
    if data not in DATA_MODES:
        raise ValueError(f"unknown data mode {data!r}; known: {', '.join(DATA_MODES)}")
    if backend == "auto":
        backend = "ray" if ray_available() else "processes"
        if backend == "processes":
            echo(f"Ray is not installed ({INSTALL_RAY}); running the sweep on local processes")
    elif backend == "ray" and not ray_available():
        raise ValueError(f"Ray is not installed: {INSTALL_RAY}")
    if backend == "processes" and (address is not None or data != "shared"):
        raise ValueError("--address and shipped data need Ray")
    plan.check_settings(settings.record())
    run_ids = prepare(keys, settings, plan, retry_failed=True)
    state = statuses(run_ids.values())
    todo = [k for k in keys if state[run_ids[k.id]] != "succeeded"]
    resumed = [k.id for k in todo if take_over(run_ids[k.id])]  # left running by an earlier start
    echo(f"{len(keys)} runs: {len(keys) - len(todo)} succeeded before, {len(todo)} to run on {backend}"
         + (f" ({len(resumed)} resumed from their checkpoints)" if resumed else ""))
    by_run = {run_ids[k.id]: k for k in todo}
    n_done = 0

    def done(run_id: int, row: dict[str, Any]) -> None:
        nonlocal n_done
        n_done += 1
        sm = (row.get("summary") or {}).get("eval/success_rate/max_smoothed")
        wall = row.get("wall_s", math.nan)
        echo(f"[{n_done}/{len(todo)}] {by_run[run_id].id} run {run_id} {row['status']} "
             f"success(max smoothed)={metric_text(sm)} " + (f"in {wall:.0f}s" if math.isfinite(wall) else "(not timed here)")
             + (f" on {row['node']}" if row.get("node") else ""))

    if todo:
        ids = [run_ids[k.id] for k in todo]
        if backend == "ray":
            run_on_ray(ids, done, address=address, num_cpus=num_cpus, max_retries=max_retries,
                       data=data, node_data_dir=node_data_dir, node_database_url=node_database_url)
        else:
            run_in_processes(ids, workers or os.cpu_count() or 1, done)
    rows = [key_row(k, run_summary(run_ids[k.id])) for k in keys]
    return {"backend": backend, "submitted": [k.id for k in todo], "rows": rows}


def plan_path(name: str) -> Path:
    """Where a named sweep keeps its plan: `sweeps/<name>/plan.json` in the data folder."""
    if not name or "/" in name or name.startswith("."):
        raise ValueError(f"a sweep name is a plain folder name, got {name!r}")
    return paths.data_dir() / "sweeps" / name / "plan.json"
