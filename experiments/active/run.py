"""Active query selection against uniform sampling: the advantage model's preference accuracy on a
fixed held-out set after 50, 100 and 200 oracle preferences (issue: ask humans the pairs that teach
the most).

    PAWS_DATA_DIR=paws-repro python -m experiments.active --datasets 1 2 \
        --work paws-repro-active --out experiments/active

For each scheme the script works in its own copy of the source store (`--work/<scheme>/`, the
datasets linked, not copied), so one scheme's batches never change another's candidates. In each
copy, for every dataset and seed:
1. round 1 is the paper's sparse batch of the first size (`paws label oracle`'s batch for that size
   and seed; the same pairs for every scheme);
2. every later round adds the difference to the next size, chosen by `trainer.labelling.active`
   from all labels so far (`uniform`: fresh pairs at random; `disagreement` / `entropy`: the
   5-member ensemble), and the expert oracle answers it;
3. after each size, the advantage model a PAWS run would fit (the `cpu` preset's 3 x 256 MLP, the
   run's early stopping on its held-out tenth) is trained on every label so far and scored on the
   held-out set: `--heldout` pairs drawn uniformly with a fixed seed, answered by the same oracle,
   exact ties left out. Reported: the share of held-out pairs it orders as the oracle does, and
   the Spearman correlation of its segment scores with the oracle's over all of D;
4. with `--policy` (the default), a PAWS run (the `cpu` preset, one thread) on the same labels is
   trained and evaluated in simulation, after that (dataset, seed, scheme)'s accuracy rows:
   reported is its success (max of the 8-point moving average, and the last point). A row whose
   PAWS run would see exactly another row's preferences (`labels_digest`: the train and held-out
   pairs the run loads; at the first size every scheme has the same round 1) on the same data
   and seed takes that row's result instead of training the same run again (`policy_shared`).

Every finished (dataset, seed, scheme) writes its rows to `--out/results.json`; a second start
skips them, and finds the rounds it had already stored by their batch names. A PAWS run's id is
written into its row as soon as the run exists, so a cut-off run resumes from its checkpoint. `results.md` (mean
± 2 SE over seeds) and `accuracy_vs_preferences.png` are rewritten after each.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from experiments.report import data_digest, mean_2se, run_command, write_block

SCHEMES = ("uniform", "disagreement", "entropy")
HELDOUT_SEED = 20261217
# PAWS's stopping rule when these results were measured (its default then; README): named in every
# run, so that the runs mean the same whichever rule PAWS's defaults hold.
HELD_OUT = {"stop_on": "heldout", "adv_max_steps": 500}


def prepare_store(source: Path, work: Path) -> None:
    """`work` as a copy of the store at `source` with its datasets linked (once)."""
    from storage import db

    if (work / "paws.sqlite").exists():
        return
    work.mkdir(parents=True, exist_ok=True)
    (work / "datasets").symlink_to((source / "datasets").resolve())
    db.copy_store(source / "paws.sqlite", work / "paws.sqlite")


def expert_teacher(dataset_id: int) -> tuple[Any, Any]:
    """The dataset's row and its expert oracle."""
    from storage import db
    from storage.datasets import dataset_folder, get_dataset, load_metadata
    from trainer.labelling.oracle import teacher_for
    from trainer.labelling.teachers import TeacherConfig

    with db.session() as s:
        ds = get_dataset(s, dataset_id)
    return ds, teacher_for(load_metadata(ds), TeacherConfig("expert"), dataset_folder(ds))


def oracle_scores(dataset_id: int) -> tuple[np.ndarray, Any]:
    """The expert oracle's score of every segment of the dataset, and the teacher."""
    from storage.datasets import segment_arrays
    from trainer.labelling.oracle import SCORE_KEYS
    from trainer.labelling.teachers import segment_scores

    ds, teacher = expert_teacher(dataset_id)
    return segment_scores(teacher, ds.task, segment_arrays(ds, SCORE_KEYS)), teacher


def heldout_pairs(scores: np.ndarray, n: int, rtol: float) -> np.ndarray:
    """`n` uniform pairs of distinct segments with a fixed seed, exact ties left out: (n', 2)."""
    from trainer.labelling.teachers import exact_ties

    rng = np.random.default_rng(HELDOUT_SEED)
    pairs = rng.integers(0, len(scores), size=(n, 2))
    pairs = pairs[pairs[:, 0] != pairs[:, 1]]
    return pairs[~exact_ties(scores[pairs[:, 0]], scores[pairs[:, 1]], rtol)]


def batch_named(dataset_id: int, name: str) -> int | None:
    """The id of the dataset's first batch called `name`, if any."""
    from storage import db
    from storage import labels as store

    with db.session() as s:
        return next((int(b.id) for b in store.list_batches(s, dataset_id) if b.name == name), None)


def next_round(dataset_id: int, n: int, scheme: str, batches: list[int], seed: int, name: str,
               teacher: Any) -> int:
    """A batch of `n` pairs chosen by `scheme` from the labels of `batches`, answered by the oracle."""
    from storage import db
    from storage import labels as store
    from trainer.labelling.active import select_batch
    from trainer.labelling.oracle import label_batch

    batch_id = batch_named(dataset_id, name)
    if batch_id is None:
        choice = select_batch(dataset_id, n, scheme, batches, seed=seed)
        with db.session() as s:
            batch_id = int(store.create_batch(s, dataset_id=dataset_id, pairs=[(int(a), int(b)) for a, b in choice.pairs],
                                              scheme=scheme, seed=seed, selection=choice.record, name=name).id)
    label_batch(batch_id, teacher, seed)  # answers only what it has not answered yet
    return batch_id


def round_names(scheme: str, seed: int, sizes: list[int]) -> list[str]:
    """The batch names of the rounds up to each size: the sparse batch, then one a later round."""
    return [f"sparse-{sizes[0]}-s{seed}",
            *(f"{scheme}-r{r}-{b - a}-s{seed}" for r, (a, b) in enumerate(zip(sizes, sizes[1:]), start=2))]


def holds_rounds(row: dict[str, Any], sizes: list[int]) -> bool:
    """Whether the current store holds the row's batches, under its dataset and the rounds' names
    (a store made again, in a new data folder, gives other batches those ids)."""
    from storage import db
    from storage import labels as store

    names = round_names(row["scheme"], row["seed"], sizes[:len(row["batches"])])
    with db.session() as s:
        have = {b.id: b.name for b in store.list_batches(s, row["dataset_id"])}
    return all(have.get(b) == name for b, name in zip(row["batches"], names))


def run_spec(dataset_id: int, batches: list[int], seed: int, labeller: str,
             options: dict[str, Any] | None = None) -> dict[str, Any]:
    """The spec of the PAWS run on these batches' labels (the `cpu` preset, one thread, and the
    held-out stopping rule its results were measured with, unless `options` name another)."""
    from storage.runspec import RunSpec

    return RunSpec.make(dataset_id=dataset_id, algo="paws", seed=seed, batch_ids=batches, labeller=labeller,
                        options={"runtime": {"threads": 1}, **HELD_OUT, **(options or {})}).to_json()


def labels_digest(row: dict[str, Any], labeller: str) -> str:
    """sha256 (12 hex digits) of the preferences the row's PAWS run loads: its train and held-out
    pairs, in order. Two rows with the same digest, data and seed train the same run."""
    import hashlib

    from trainer.learn.data import load
    from trainer.service.train_job import resolve

    _, cfg = resolve(run_spec(row["dataset_id"], row["batches"], row["seed"], labeller))
    data = load(cfg.data, cfg.seed)
    h = hashlib.sha256()
    for part in (data.train, data.val):
        for key in sorted(part):
            h.update(key.encode() + np.ascontiguousarray(part[key]).tobytes())
    return h.hexdigest()[:12]


def twin(row: dict[str, Any], rows: list[dict[str, Any]]) -> dict[str, Any] | None:
    """Another row with a PAWS result on the same data, seed and preferences as `row`, if any."""
    key = ("data_digest", "seed", "labels_digest")
    return next((r for r in rows if r is not row and "success" in r and "policy_shared" not in r
                 and all(r.get(k) is not None and r.get(k) == row.get(k) for k in key)), None)


def advantage_quality(dataset_id: int, batches: list[int], seed: int, oracle: np.ndarray,
                      heldout: np.ndarray, labeller: str) -> dict[str, Any]:
    """Fit the advantage model a PAWS run would on these batches' labels; its agreement with the
    oracle on the held-out pairs and its rank correlation with the oracle over D."""
    from scipy.stats import spearmanr

    from trainer.labelling.active import advantage_scores
    from trainer.learn.data import load
    from trainer.service.train_job import resolve

    _, cfg = resolve(run_spec(dataset_id, batches, seed, labeller))
    data = load(cfg.data, cfg.seed)
    a, info = advantage_scores(cfg, data)
    train = {tuple(sorted(p)) for p in zip(data.train["seg_1"].tolist(), data.train["seg_2"].tolist())}
    keep = np.array([tuple(sorted(p)) not in train for p in heldout.tolist()])
    h = heldout[keep]
    agree = np.sign(a[h[:, 1]] - a[h[:, 0]]) == np.sign(oracle[h[:, 1]] - oracle[h[:, 0]])
    return {"labels": int(data.n_labels), "heldout_pairs": int(len(h)), "accuracy": float(agree.mean()),
            "spearman": float(spearmanr(a, oracle).statistic), "adv_steps": info.get("train/adv_steps")}


def one(dataset_id: int, seed: int, scheme: str, sizes: list[int], heldout_n: int) -> list[dict[str, Any]]:
    """Rounds up to each size for one dataset, seed and scheme in the current store; a row a size."""
    from storage import db
    from storage.datasets import get_dataset
    from trainer.labelling.oracle import label_oracle

    with db.session() as s:
        task = get_dataset(s, dataset_id).task
    oracle, teacher = oracle_scores(dataset_id)
    heldout = heldout_pairs(oracle, heldout_n, teacher.tie_rtol)
    batches = [label_oracle(dataset_id, sizes[0], teacher, seed=seed).batch_id]
    rows = []
    for r, size in enumerate(sizes, start=1):
        t0 = time.monotonic()
        if r > 1:
            n = size - sizes[r - 2]
            batches.append(next_round(dataset_id, n, scheme, batches, seed * 1000 + r,
                                      f"{scheme}-r{r}-{n}-s{seed}", teacher))
        t1 = time.monotonic()
        q = advantage_quality(dataset_id, batches, seed, oracle, heldout, teacher.labeller_name())
        rows.append({"task": task, "dataset_id": dataset_id, "seed": seed, "scheme": scheme, "preferences": size,
                     "batches": list(batches), "select_s": round(t1 - t0, 1),
                     "fit_s": round(time.monotonic() - t1, 1), **q})
        print(f"{task} s{seed} {scheme} {size}: accuracy {q['accuracy']:.3f} spearman {q['spearman']:.3f} "
              f"({q['labels']} labels; select {t1 - t0:.0f} s, fit {time.monotonic() - t1:.0f} s)", flush=True)
    return rows


def redo(old: list[dict[str, Any]], new: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The rows of a (dataset, seed, scheme) made again in a store that lost their batches. A new
    row whose accuracy is the old row's to the bit was fitted on the same labels, so it keeps the
    old row's PAWS result; any other gets a PAWS run of its own."""
    before = {r["preferences"]: r for r in old}
    for row in new:
        prev = before.get(row["preferences"], {})
        same = prev.get("accuracy") == row["accuracy"] and prev.get("spearman") == row["spearman"]
        print(f"{row['task']} s{row['seed']} {row['scheme']} {row['preferences']}: made again, accuracy "
              f"{row['accuracy']:.4f} (before {prev.get('accuracy')}; {'the same' if same else 'differs'})", flush=True)
        if same and "success" in prev:
            row.update({k: prev[k] for k in ("policy_status", "success", "success_last", "policy_s") if k in prev},
                       policy_run_before=prev.get("policy_run"))
    return new


def policy_success(row: dict[str, Any], labeller: str, options: dict[str, Any], save: Any) -> None:
    """Train (or resume) the PAWS run on the row's labels in the current store (`options`: config
    overrides) and put its success into the row; `save()` is called once the run exists and again
    when it has ended."""
    from storage import db
    from storage import runs as runstore
    from trainer.service.pipeline import run_summary
    from trainer.service.sweep import execute_run
    from trainer.service.train_job import create_local_run, take_over

    spec = run_spec(row["dataset_id"], row["batches"], row["seed"], labeller, options)
    run_id = row.get("policy_run")
    with db.session() as s:
        have = {r.id: r.status for r in runstore.list_runs(s, limit=10**9)}
        if run_id in have and json.loads(runstore.get_run(s, run_id).config_json) != json.loads(json.dumps(spec)):
            have.pop(run_id)  # that id is another run in this store (a store made again)
    if run_id not in have:  # none yet, or the store lost it
        row["policy_run"] = run_id = create_local_run(spec)
        save()
    if have.get(run_id) in runstore.FINAL:  # ended before its row was written
        result = {**run_summary(run_id), "wall_s": row.get("policy_s", float("nan"))}
    else:
        if run_id in have:
            take_over(run_id)
        result = execute_run(run_id)
    summary = result.get("summary") or {}
    row.update(policy_status=result["status"], success=summary.get("eval/success_rate/max_smoothed"),
               success_last=summary.get("eval/success_rate/last"), policy_s=round(result["wall_s"], 1))
    save()
    print(f"{row['task']} s{row['seed']} {row['scheme']} {row['preferences']}: PAWS {result['status']}, success "
          f"{row['success']} (run {run_id}, {result['wall_s']:.0f} s)", flush=True)


def _pm(m: float, se: float, digits: int) -> str:
    return f"{m:.{digits}f}" + ("" if math.isnan(se) else f" ± {se:.{digits}f}")


def paired_lines(rows: list[dict[str, Any]]) -> list[str]:
    """Each scheme against uniform sampling, paired by seed: a seed's two rows share their data,
    round 1 and held-out pairs, so their difference leaves out what the seed does to both. Mean ± 2
    SE over the seeds where both rows have the metric, and on how many seeds the scheme is ahead.
    Sizes where the scheme's preferences are uniform's (the shared round 1) are left out."""
    by = {(r["task"], r["preferences"], r["scheme"], r["seed"]): r for r in rows}
    metrics = (("accuracy", 100, 1), ("spearman", 1, 3), ("success", 100, 0))
    out = ["| task | preferences | scheme | held-out accuracy | Spearman | PAWS success |",
           "| --- | ---: | --- | ---: | ---: | ---: |"]
    for task, size, scheme in sorted({k[:3] for k in by if k[2] != "uniform"}):
        pairs = [(by[k], by[(*k[:2], "uniform", k[3])]) for k in sorted(by)
                 if k[:3] == (task, size, scheme) and (*k[:2], "uniform", k[3]) in by]
        known = [(r["labels_digest"], b["labels_digest"]) for r, b in pairs
                 if "labels_digest" in r and "labels_digest" in b]  # a row gets it when its seed's turn comes
        if known and all(x == y for x, y in known):
            continue  # the same preferences as uniform's (round 1): nothing to compare
        cells = []
        for metric, scale, digits in metrics:
            diffs = [scale * (r[metric] - b[metric]) for r, b in pairs
                     if metric != "success" or r.get("policy_status") == b.get("policy_status") == "succeeded"]
            m, se, k = mean_2se(diffs)
            ahead = sum(d > 0 for d in diffs)
            cells.append("-" if k == 0 else f"{m:+.{digits}f}" + ("" if math.isnan(se) else f" ± {se:.{digits}f}")
                         + f" ({ahead} of {k} ahead)")
        out.append(f"| {task} | {size} | {scheme} | " + " | ".join(cells) + " |")
    return out


def markdown(rows: list[dict[str, Any]], command: str) -> str:
    out = [f"Command: `{command}`", "",
           "The advantage model's agreement with the expert oracle on the held-out pairs (%) and its "
           "Spearman correlation with the oracle's segment scores over D, and the success (%, max of the "
           "8-point moving average) of PAWS trained on the same labels (its seeds in brackets); "
           "mean ± 2 SE over seeds:", "",
           "| task | preferences | scheme | held-out accuracy | Spearman | seeds | PAWS success |",
           "| --- | ---: | --- | ---: | ---: | ---: | ---: |"]
    keys = sorted({(r["task"], r["preferences"], r["scheme"]) for r in rows})
    for task, size, scheme in keys:
        sel = [r for r in rows if (r["task"], r["preferences"], r["scheme"]) == (task, size, scheme)]
        acc, acc_se, n = mean_2se([100 * r["accuracy"] for r in sel])
        rho, rho_se, _ = mean_2se([r["spearman"] for r in sel])
        ok = [100 * r["success"] for r in sel if r.get("policy_status") == "succeeded"]
        succ = _pm(*mean_2se(ok)[:2], 0) + f" ({len(ok)})" if ok else "-"
        out.append(f"| {task} | {size} | {scheme} | {_pm(acc, acc_se, 1)} | {_pm(rho, rho_se, 3)} | {n} | {succ} |")
    if any(r["scheme"] != "uniform" for r in rows):
        out += ["", "Against uniform sampling, paired by seed (the scheme's row minus uniform's of the same "
                "seed; points of accuracy and success, Spearman's difference; mean ± 2 SE over seeds):", "",
                *paired_lines(rows)]
    shared = [r for r in rows if "policy_shared" in r]
    if shared:
        one = len(shared) == 1
        out += ["", f"{len(shared)} {'row has' if one else 'rows have'} exactly another scheme's preferences (the "
                "same labels digest, data and seed: at the first size every scheme has the same round 1) and "
                f"{'shares' if one else 'share'} its PAWS run."]
    used: dict[tuple[str, str], int] = {}
    for r in rows:
        k = (r["task"], r.get("data_digest", "not recorded")[:12])
        used[k] = used.get(k, 0) + 1
    out += ["", "Data of the rows (content digest of the dataset, `paws dataset show`): " +
            ", ".join(f"{task} `{d}` ({n} rows)" for (task, d), n in sorted(used.items()))]
    return "\n".join(out) + "\n"


def page_summary(rows: list[dict[str, Any]]) -> str:
    """The results page's block: each scheme side by side per task and size (held-out accuracy / Spearman,
    and PAWS's success), then the paired differences."""
    schemes = [s for s in SCHEMES if any(r["scheme"] == s for r in rows)]
    seeds = sorted({r["seed"] for r in rows})
    out = [f"Held-out accuracy (%) / Spearman, then PAWS success (%, its number of seeds in brackets), "
           f"mean ± 2 SE over the seeds done ({len(seeds)}: " + ", ".join(map(str, seeds)) + "):", "",
           "| task | preferences | " + " | ".join(schemes) + " | " + " | ".join(f"PAWS, {s}" for s in schemes) + " |",
           "|---|---:|" + "---:|" * (2 * len(schemes))]
    for task, size in sorted({(r["task"], r["preferences"]) for r in rows}):
        quality, success = [], []
        for scheme in schemes:
            sel = [r for r in rows if (r["task"], r["preferences"], r["scheme"]) == (task, size, scheme)]
            acc, acc_se, n = mean_2se([100 * r["accuracy"] for r in sel])
            rho, rho_se, _ = mean_2se([r["spearman"] for r in sel])
            quality.append(f"{_pm(acc, acc_se, 1)} / {_pm(rho, rho_se, 3)}" if n else "-")
            ok = [100 * r["success"] for r in sel if r.get("policy_status") == "succeeded"]
            success.append(_pm(*mean_2se(ok)[:2], 0) + f" ({len(ok)})" if ok else "-")
        out.append(f"| {task} | {size} | " + " | ".join([*quality, *success]) + " |")
    if len(schemes) > 1:
        out += ["", "Each scheme minus uniform, paired by seed (mean ± 2 SE, and on how many seeds it is ahead; "
                "the first size, one round 1 for all, is left out):", "", *paired_lines(rows)]
    return "\n".join(out) + "\n"


def plot(rows: list[dict[str, Any]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = sorted({r["task"] for r in rows})
    if not tasks:
        return
    metrics = [("accuracy", "held-out accuracy % (± 2 SE)")]
    if any(r.get("policy_status") == "succeeded" for r in rows):
        metrics.append(("success", "PAWS success % (± 2 SE)"))
    fig, axes = plt.subplots(len(metrics), len(tasks), figsize=(4.2 * len(tasks), 3.4 * len(metrics)),
                             squeeze=False)
    for (metric, label), row_axes in zip(metrics, axes):
        for ax, task in zip(row_axes, tasks):
            for scheme in SCHEMES:
                pts = {r["preferences"]: [] for r in rows if (r["task"], r["scheme"]) == (task, scheme)}
                for r in rows:
                    if (r["task"], r["scheme"]) == (task, scheme) and (
                            metric == "accuracy" or r.get("policy_status") == "succeeded"):
                        pts[r["preferences"]].append(100 * r[metric])
                sizes = sorted(n for n, v in pts.items() if v)
                if not sizes:
                    continue
                stats = [mean_2se(pts[n]) for n in sizes]
                ax.errorbar(sizes, [m for m, _, _ in stats], yerr=[0 if math.isnan(se) else se for _, se, _ in stats],
                            marker="o", capsize=3, label=scheme)
            ax.set_xscale("log")
            ax.minorticks_off()
            ticks = sorted({r["preferences"] for r in rows if r["task"] == task})
            ax.set_xticks(ticks, [str(n) for n in ticks])
            ax.set_title(task)
            ax.set_xlabel("preferences")
            if metric == "success":
                ax.set_ylim(0, 100)
        row_axes[0].set_ylabel(label)
    axes[0][-1].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write(rows: list[dict[str, Any]], out: Path, command: str, save_rows: bool = True,
          page: Path | None = None) -> None:
    """results.json (unless only reporting: a running evaluation may be adding to it), results.md,
    the plot and, given `page`, the results page's block."""
    if save_rows:
        tmp = out / "results.json.tmp"
        tmp.write_text(json.dumps(rows, indent=1))
        os.replace(tmp, out / "results.json")
    (out / "results.md").write_text(markdown(rows, command))
    plot(rows, out / "accuracy_vs_preferences.png")
    if page is not None:
        write_block(page, "active-results", page_summary(rows))


def main() -> None:
    ap = argparse.ArgumentParser(prog="python -m experiments.active", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--datasets", nargs="+", type=int, required=True, help="dataset ids in the source store")
    ap.add_argument("--schemes", nargs="+", default=["uniform", "disagreement"], choices=SCHEMES)
    ap.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    ap.add_argument("--sizes", nargs="+", type=int, default=[50, 100, 200], help="preferences, increasing")
    ap.add_argument("--heldout", type=int, default=2000, help="held-out pairs drawn (before ties are left out)")
    ap.add_argument("--work", type=Path, required=True, help="folder for one store copy a scheme")
    ap.add_argument("--out", type=Path, default=Path("experiments/active"))
    ap.add_argument("--no-policy", dest="policy", action="store_false",
                    help="leave out the PAWS runs on each size's labels (accuracy only)")
    ap.add_argument("--option", default="{}", help="JSON config overrides for the PAWS runs")
    ap.add_argument("--report-only", action="store_true", help="rewrite the table and plot from results.json")
    ap.add_argument("--page", type=Path, help="with --report-only, also write the summary between the page's "
                    "<!-- active-results:begin/end --> lines, added at its end if it has none (make report)")
    args = ap.parse_args()
    options = json.loads(args.option)
    if any(b <= a for a, b in zip(args.sizes, args.sizes[1:])) or args.sizes[0] < 1:
        ap.error(f"--sizes must be positive and increasing, got {args.sizes}")
    from storage import paths

    source = paths.data_dir()
    args.out.mkdir(parents=True, exist_ok=True)
    results = args.out / "results.json"
    rows: list[dict[str, Any]] = json.loads(results.read_text()) if results.is_file() else []
    command = run_command("experiments.active", sys.argv[1:])
    if args.page and not args.report_only:
        ap.error("--page goes with --report-only")
    if args.page and not args.page.is_file():
        ap.error(f"--page {args.page}: no such page")
    if args.report_only:
        write(rows, args.out, command, save_rows=False, page=args.page)
        print(markdown(rows, command))
        return
    for scheme in args.schemes:
        prepare_store(source, (args.work / scheme).resolve())

    def save() -> None:
        write(rows, args.out, command)

    for seed in args.seeds:  # seed by seed, so that a cut-off run has whole seeds of every scheme
        for ds in args.datasets:
            for scheme in args.schemes:
                paths.configure((args.work / scheme).resolve())
                group = [r for r in rows if (r["dataset_id"], r["seed"], r["scheme"]) == (ds, seed, scheme)]
                if group and not all(holds_rounds(r, args.sizes) for r in group):
                    rows = [r for r in rows if r not in group]
                    rows += redo(group, one(ds, seed, scheme, args.sizes, args.heldout))
                elif not group:
                    rows += one(ds, seed, scheme, args.sizes, args.heldout)
                labeller = expert_teacher(ds)[1].labeller_name()
                for r in rows:  # rows on this store's data (their batches are its) name that data
                    if (r["dataset_id"], r["seed"], r["scheme"]) == (ds, seed, scheme):
                        r.setdefault("data_digest", data_digest(ds))
                        if "labels_digest" not in r:
                            r["labels_digest"] = labels_digest(r, labeller)
                save()
                for row in [r for r in rows if (r["dataset_id"], r["seed"], r["scheme"]) == (ds, seed, scheme)
                            and r["preferences"] in args.sizes and args.policy and "success" not in r]:
                    same = twin(row, rows) if not options else None
                    if same is not None:
                        row.update({k: same[k] for k in ("policy_status", "success", "success_last", "policy_s")},
                                   policy_shared={"scheme": same["scheme"], "run": same.get("policy_run")})
                        print(f"{row['task']} s{seed} {scheme} {row['preferences']}: the preferences of "
                              f"{same['scheme']}'s row, so its PAWS result ({same['success']})", flush=True)
                        save()
                        continue
                    policy_success(row, labeller, options, save)
    paths.configure(None)
    print(markdown(rows, command))


if __name__ == "__main__":
    main()
