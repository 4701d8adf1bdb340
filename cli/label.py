"""`paws label oracle | batch`: comparisons labelled by an oracle teacher, and batches for the
label page (made by `storage.batchspec.make_batch`, their pairs chosen in this process)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from cli import options as opt
from cli.common import CliError, Progress, integers
from storage import db
from storage import jobs as jobstore
from storage import labels as store
from storage.batchspec import BatchSpec
from storage.datasets import dataset_folder, get_dataset, load_metadata
from storage.models import row_id

app = typer.Typer(help="Create comparisons and labels.", no_args_is_help=True)


@app.command("oracle")
def label_oracle_cmd(
    dataset: Annotated[int, opt.dataset()],
    pairs: Annotated[Optional[int], opt.pairs("Number of comparisons to create.")] = None,
    teacher: Annotated[str, typer.Option(help="expert (summed expert log-likelihood), advantage (the same centred at each state) "
                                             "or return (summed reward).")] = "expert",
    seed: Annotated[int, opt.seed("Seed for pair sampling and noisy answers.")] = 0,
    scheme: Annotated[str, typer.Option(help="Pairing: sparse (each segment once) or uniform.")] = "sparse",
    batch: Annotated[Optional[int], opt.id_option("Label an existing batch instead of drawing pairs.")] = None,
    sigma: Annotated[float, typer.Option(help="Std of the Gaussian around the scripted expert.")] = 0.3,
    beta: Annotated[Optional[float], typer.Option(help="Boltzmann rationality (default: deterministic).")] = None,
    mistake_rate: Annotated[float, opt.share("Probability of flipping an answer.")] = 0.0,
    equal_threshold: Annotated[float, typer.Option(help="Score gap at or below which the answer is equal.",
                                                   min=0.0)] = 0.0,
    checkpoint: Annotated[Optional[str], typer.Option(
        help="SAC checkpoint to use as the expert (default: the dataset's best level, where it is one).")] = None,
) -> None:
    """Have an oracle teacher label comparisons; re-running adds nothing twice."""
    from trainer.labelling.oracle import label_oracle, teacher_for
    from trainer.labelling.teachers import TeacherConfig

    if (pairs is None) == (batch is None):
        raise CliError("give exactly one of --pairs N (draw new comparisons) or --batch ID")
    if checkpoint and not Path(checkpoint).is_file():
        raise CliError(f"checkpoint {checkpoint!r} does not exist")
    cfg = TeacherConfig(name=teacher, sigma=sigma, beta=beta, mistake_rate=mistake_rate,
                        equal_threshold=equal_threshold, checkpoint=checkpoint)
    with db.session() as s:
        ds = get_dataset(s, dataset)
        if batch is not None and store.get_batch(s, batch).dataset_id != dataset:
            raise CliError(f"batch {batch} is not a batch of dataset {dataset}")
        # before a batch is drawn: a command that fails leaves nothing behind
        store.check_oracle_name(s, teacher_for(load_metadata(ds), cfg, dataset_folder(ds)).labeller_name())
    r = label_oracle(dataset, pairs or 0, cfg, seed=seed, scheme=scheme, batch_id=batch)
    typer.echo(f"batch {r.batch_id}: {r.comparisons} comparisons, {r.new_labels} new labels by "
               f"{r.labeller}; exact ties {r.ties} ({100 * r.tie_share:.1f} %); batch label counts {r.counts}")
    typer.echo(str(r.batch_id))


def render_now(batch_id: int, workers: Optional[int] = None) -> dict:
    """Render a batch's pending clips in this process tree, with a progress bar."""
    from trainer.labelling.clips import render_batch

    with Progress(0, f"clips of batch {batch_id}", unit="clip") as bar:
        return render_batch(batch_id, workers=workers, progress=bar.set)


@app.command("batch")
def label_batch_cmd(
    dataset: Annotated[int, opt.dataset()],
    pairs: Annotated[int, opt.pairs()],
    scheme: Annotated[str, typer.Option(help="sparse (each segment once) or uniform.")] = "sparse",
    labels_per_pair: Annotated[int, typer.Option(help="Human labels wanted per pair (>1 for agreement).")] = 1,
    seed: Annotated[int, opt.seed("Seed for pair sampling.")] = 0,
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
    """Create a batch for human labelling and queue its clip renders; prints the batch id last.
    The bounds of its values are those of POST /api/batches (`storage.batchspec.BatchSpec`)."""
    from trainer.labelling.batches import make_batch_here

    spec = BatchSpec(dataset_id=dataset, n_pairs=pairs, scheme=scheme, seed=seed, labels_per_pair=labels_per_pair,
                     camera=camera, size=size, fps=fps, fmt=fmt, select=select,
                     from_labels=integers(from_labels, "--from-labels", 1), members=members,
                     diversity=diversity, instructions=instructions, gold_fraction=gold_fraction,
                     min_viewing=min_viewing)
    batch, job = make_batch_here(spec)
    if wait:
        with db.session() as s:  # this process does the job's work: take it off the queue
            jobstore.request_cancel(s, job_id=row_id(job))
        r = render_now(row_id(batch))
        typer.echo(f"rendered {r['rendered']} clips, {r['failed']} failed")
    else:
        typer.echo(f"render job {job.id} queued; `paws worker` renders it")
    typer.echo(f"batch {batch.name}: {batch.n_pairs} comparisons")
    typer.echo(str(batch.id))


def register(root: typer.Typer) -> None:
    root.add_typer(app, name="label")
