"""Temporal credit assignment, measured on finished runs: the paper's Fig. 1 and Table 11.

    PAWS_DATA_DIR=paws-table1 python -m experiments.credit --results experiments/table1/results.json \
        --out experiments/table1 --page docs/results/ten-tasks.md

Both compare a run with the expert: the best level's SAC actor, the oracle that labelled the run's
preferences (`trainer.labelling.oracle.teacher_for`).

- **Advantages (Fig. 1).** A PAWS run's advantage model A_phi scores every segment of D per step
  (`trainer.algos.paws.score_all`). The expert's advantage of a step is
  log pi*(a_t|s_t) - E_{a ~ pi*(.|s_t)} log pi*(a|s_t) (the `advantage` oracle's score). Spearman's
  rank correlation between the two is taken over whole segments (A(tau) = sum_t gamma^t A_phi
  against the expert's sum) and over single steps (every step of D). The paper's claim: segments
  are ranked right, single steps are not. The figure bins D by the expert's rank and plots the
  learned value's mean per bin, segments on top and steps below.
- **Likelihoods (Table 11).** For each of `SEGMENTS` segments of D (one fixed draw a dataset, the
  same for every run on it), Spearman's rank correlation over the segment's steps between the
  expert's log-likelihood of the data's actions and the trained policy's, then the mean over the
  segments. Compared between PAWS (segment weights) and PAWS-state (step weights) of the same seed.

Differences from the paper: the paper trains Fig. 1's advantage model on preferences over every
segment and Table 11's runs with the transformer advantage model at 50 preferences; here both come
from the runs a results file holds (the MLP advantage model at that file's preference count).

- **Where the weight went.** For each PAWS run, its own weights of Eq. 5-9 (`paws inspect
  weights`, `trainer.learn.inspect.weight_shares`) by segment start, each start bin's share of the
  weight over its share of D, and the best level's share of the weight beside its share of D: a
  run that puts too little weight on the first steps of an episode shows a ratio well below 1 at
  the first bins.

Per-run numbers are kept in `--out`/credit.json, so a second call computes only new runs (and the
weight split of a PAWS run measured before it was kept, where its folder is still there).
"""

from __future__ import annotations

import argparse
import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Optional

import numpy as np

from experiments.report import mean_2se, write_block

SEGMENTS = 100
"""Segments a task's likelihood correlation is averaged over (the paper's Appendix G: 100)."""

BINS = 50
"""Bins of the expert's rank in the figure."""

PAPER_TABLE11 = {  # Spearman's r, state / segment, mean over 5 seeds (the paper's Table 11)
    "button-press-v3": (0.164, 0.177), "door-open-v3": (0.276, 0.303), "drawer-open-v3": (0.162, 0.175),
    "faucet-close-v3": (-0.153, -0.132), "lever-pull-v3": (0.030, 0.032), "peg-insert-side-v3": (0.089, 0.093),
    "plate-slide-v3": (0.016, 0.023), "push-back-v3": (0.036, 0.056), "sweep-into-v3": (0.124, 0.125),
    "window-close-v3": (-0.018, 0.005),
}


def spearman(x: np.ndarray, y: np.ndarray) -> float:
    """Spearman's rank correlation of two equally long vectors (SciPy's, the paper's Eq. 26: ties
    share their mean rank); NaN where either is constant."""
    import warnings

    from scipy.stats import spearmanr

    with warnings.catch_warnings():  # a constant input is NaN, said by the value
        warnings.simplefilter("ignore")
        return float(spearmanr(np.asarray(x, np.float64), np.asarray(y, np.float64)).statistic)


def rowwise_spearman(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Spearman's r of each row of (K, T) arrays with the same row of the other -> (K,)."""
    return np.array([spearman(a, b) for a, b in zip(x, y)])


def segment_sums(per_step: np.ndarray, gamma: float = 1.0) -> np.ndarray:
    """sum_t gamma^t x_t: (K, T) -> (K,), PAWS's own segment score (`trainer.learn.maths.segment_scores`)."""
    import torch

    from trainer.learn.maths import segment_scores

    return segment_scores(torch.as_tensor(per_step), gamma).numpy()


def binned_by_rank(key: np.ndarray, value: np.ndarray, bins: int = BINS) -> tuple[np.ndarray, np.ndarray]:
    """Sort by `key`, cut into `bins` equal runs, and give each run's centre (its rank as a share
    of the whole, 0-1) and the mean of `value` there."""
    order = np.argsort(key, kind="stable")  # order[r]: the element of rank r
    ranks = np.array_split(np.arange(len(key)), bins)
    centre = np.array([r.mean() for r in ranks]) / max(len(key) - 1, 1)
    return centre, np.array([value[order[r]].mean() for r in ranks])


@dataclass(frozen=True)
class Expert:
    """The per-step log-likelihood and advantage of D's actions under a dataset's expert."""

    log_prob: np.ndarray  # (K, T)
    advantage: np.ndarray  # (K, T)


def expert_of(dataset_id: int) -> tuple[Expert, np.ndarray, np.ndarray]:
    """The expert's scores of every step of the dataset, and the dataset's obs and action arrays."""
    from storage import db
    from storage.datasets import dataset_folder, get_dataset, load_metadata, segment_arrays
    from trainer.behaviour.policies import SACPolicy
    from trainer.labelling.oracle import teacher_for
    from trainer.labelling.teachers import TeacherConfig

    with db.session() as s:
        ds = get_dataset(s, dataset_id)
    teacher = teacher_for(load_metadata(ds), TeacherConfig(name="expert"), dataset_folder(ds))
    if not (path := teacher.checkpoint_path()):
        raise ValueError(f"dataset {dataset_id} ({ds.task}) has no SAC expert: its best level is not a checkpoint")
    segs = segment_arrays(ds, ("obs", "action"))
    obs, action = segs["obs"].astype(np.float32), segs["action"].astype(np.float32)
    policy = SACPolicy(path)
    log_prob = policy.log_prob(obs, action)
    return Expert(log_prob, log_prob - policy.expected_log_prob(obs)), obs, action


def learned_advantage(folder: Path, obs: np.ndarray, action: np.ndarray,
                      bf16: bool | None = None) -> tuple[np.ndarray, float]:
    """A PAWS run's advantage model's per-step scores of D (K, T) and the run's gamma, in the precision
    the run used (`bf16`, its summary's `runtime/bf16`; None: as its config resolves here)."""
    import torch

    from trainer.algos import paws
    from trainer.learn.config import build
    from trainer.learn.data import OfflineData

    cfg = build(paws.Config, json.loads((folder / "config.json").read_text())["config"])
    if bf16 is not None:
        cfg.runtime.bf16 = bf16
    saved = torch.load(folder / "checkpoints" / "advantage.pt", map_location="cpu", weights_only=True)
    model = paws.build_advantage_model(cfg, int(saved["obs_dim"]), int(saved["action_dim"]))
    model.load_state_dict(saved["state_dict"])
    empty = {"seg_1": np.zeros(0, np.int64), "seg_2": np.zeros(0, np.int64), "label": np.zeros(0)}
    data = OfflineData(task="", obs=obs, action=action, train=empty, val=empty, n_labels=0)
    return paws.score_all(model, data, cfg, torch.device("cpu")), float(cfg.gamma)


def policy_log_prob(folder: Path, obs: np.ndarray, action: np.ndarray) -> np.ndarray:
    """The run's final policy's log pi(a_t|s_t) of the given steps: (K, T, .) -> (K, T)."""
    import torch

    from trainer.learn.policy import load_policy

    with torch.no_grad():
        return load_policy(folder).log_prob(torch.as_tensor(obs), torch.as_tensor(action)).double().numpy()


def likelihood_segments(n_segments: int, dataset_id: int) -> np.ndarray:
    """The fixed draw of `SEGMENTS` segment indices of a dataset (the same for every run on it)."""
    return np.sort(np.random.default_rng(dataset_id).choice(n_segments, min(SEGMENTS, n_segments), replace=False))


def measure_run(row: dict[str, Any], folder: Path, expert: Expert, obs: np.ndarray,
                action: np.ndarray) -> dict[str, Any]:
    """One run's numbers: the likelihood correlation (every PAWS kind) and, for a run with an
    advantage model, the advantage correlations and the figure's binned curves."""
    idx = likelihood_segments(len(obs), int(row["dataset_id"]))
    lik = rowwise_spearman(policy_log_prob(folder, obs[idx], action[idx]), expert.log_prob[idx])
    out: dict[str, Any] = {"key": row["key"], "task": row["task"], "algo": row["algo"], "seed": row["seed"],
                           "git_revision": row.get("git_revision"), "likelihood_spearman": float(np.nanmean(lik))}
    if row["algo"] == "paws":
        out.update(weight_split(folder))
    if (folder / "checkpoints" / "advantage.pt").is_file():
        # a run from before `runtime/bf16` was kept computed in fp32
        learned, gamma = learned_advantage(folder, obs, action, bool((row.get("summary") or {}).get("runtime/bf16")))
        seg_l, seg_e = segment_sums(learned, gamma), segment_sums(expert.advantage)
        out.update({
            "segment_spearman": spearman(seg_l, seg_e),
            "step_spearman": spearman(learned.ravel(), expert.advantage.ravel()),
            "within_segment_spearman": float(np.nanmean(rowwise_spearman(learned, expert.advantage))),
            "segment_curve": [a.tolist() for a in binned_by_rank(seg_e, standardised(seg_l))],
            "step_curve": [a.tolist() for a in binned_by_rank(expert.advantage.ravel(), standardised(learned.ravel()))],
        })
    return out


def weight_split(folder: Path) -> dict[str, Any]:
    """A PAWS run's own weights by segment start and by level, beside D's shares (None where its
    folder keeps no weights, as a run from before they were kept, so that it is not asked again)."""
    from trainer.learn.inspect import NoWeights, weight_shares

    try:
        ws = weight_shares(folder)
    except NoWeights:
        return {"weight_by_start": None}
    return {"start_bins": ws.by_start.groups, "weight_by_start": ws.by_start.weight, "data_by_start": ws.by_start.data,
            "levels": ws.by_level.groups, "weight_by_level": ws.by_level.weight, "data_by_level": ws.by_level.data}


def standardised(x: np.ndarray) -> np.ndarray:
    return (x - x.mean()) / (x.std() or 1.0)


def measured(rows: list[dict[str, Any]], cache: Path, data_dir: Path) -> tuple[list[dict[str, Any]], list[str]]:
    """The per-run numbers of every finished PAWS and PAWS-state main run of `rows`, computed for
    those `cache` does not hold yet (and written to it after each dataset), the weight split added
    to a cached PAWS run without it whose folder is there, and the names of those it cannot
    compute: their run folders are not in `data_dir` (a data folder made again on another machine
    holds the data, not the earlier runs)."""
    have = {m["key"]: m for m in (json.loads(cache.read_text()) if cache.is_file() else [])}

    def there(r: dict[str, Any]) -> bool:
        return (data_dir / r["folder"] / "checkpoints" / "policy.pt").is_file()

    def save() -> None:
        tmp = cache.with_name(cache.name + ".tmp")
        tmp.write_text(json.dumps(sorted(have.values(), key=lambda m: m["key"]), indent=1))
        os.replace(tmp, cache)

    mains = [r for r in rows if r["status"] == "succeeded" and r["algo"] in ("paws", "paws-state")
             and r.get("variant", "default") == "default"]
    unsplit = [r for r in mains if r["key"] in have and r["algo"] == "paws"
               and "weight_by_start" not in have[r["key"]] and there(r)]  # measured before the split was kept
    for r in unsplit:  # only the split is added: the rest was measured on the same folder
        have[r["key"]].update(weight_split(data_dir / r["folder"]))
    if unsplit:
        save()
    todo = [r for r in mains if r["key"] not in have]
    gone = [r for r in todo if not there(r)]
    todo = [r for r in todo if r not in gone]
    for ds in sorted({int(r["dataset_id"]) for r in todo}):
        expert, obs, action = expert_of(ds)
        for r in (r for r in todo if int(r["dataset_id"]) == ds):
            have[r["key"]] = measure_run(r, data_dir / r["folder"], expert, obs, action)
        save()
    return sorted(have.values(), key=lambda m: m["key"]), [f"{r['task']} {r['algo']} seed {r['seed']}" for r in gone]


def cell(xs: list[Optional[float]]) -> str:
    m, se, n = mean_2se(xs)
    if n == 0:
        return "-"
    return f"{m:.3f}" if n == 1 else f"{m:.3f} ± {se:.3f}"


def tables(runs: list[dict[str, Any]]) -> str:
    """The page's block: Table 11 (state against segment, the paper's beside) and Fig. 1's
    correlations, per task, mean ± 2 SE over seeds."""
    tasks = sorted({m["task"] for m in runs})
    of: dict[tuple[str, str], list[dict[str, Any]]] = {(m["task"], m["algo"]): [] for m in runs}
    for m in runs:
        of[(m["task"], m["algo"])].append(m)

    def vals(task: str, algo: str, key: str) -> list[Optional[float]]:
        return [m.get(key) for m in of.get((task, algo), [])]

    seeds = {t: len(of.get((t, "paws"), [])) for t in tasks}
    lines = ["**Table 11: Spearman's r between the policy's and the expert's log-likelihoods over a segment's "
             f"steps**, the mean over {SEGMENTS} segments, then mean ± 2 SE over seeds:", "",
             "| task | seeds (state / segment) | PAWS-state (steps) | PAWS (segments) | paper: state | paper: segment |",
             "|---|---|---|---|---|---|"]
    for t in tasks:
        ps, pg = PAPER_TABLE11.get(t, (None, None))
        lines.append(f"| {t} | {len(of.get((t, 'paws-state'), []))} / {seeds[t]} | "
                     f"{cell(vals(t, 'paws-state', 'likelihood_spearman'))} | "
                     f"{cell(vals(t, 'paws', 'likelihood_spearman'))} | {'-' if ps is None else ps} | "
                     f"{'-' if pg is None else pg} |")
    lead = paired_lead(runs)
    if lead is not None:
        mean, se, n = lead
        spread = "" if math.isnan(se) else f" ± {se:.3f}"
        lines += ["", f"PAWS minus PAWS-state, paired by task and seed: {mean:+.3f}{spread} ({n} pair{'s' * (n != 1)})."]
    lines += ["", "**Fig. 1: Spearman's r between the PAWS advantage model and the expert's advantage**, "
              "mean ± 2 SE over seeds:", "",
              "| task | seeds | whole segments | single steps (all of D) | steps within a segment |", "|---|---|---|---|---|"]
    for t in tasks:
        lines.append(f"| {t} | {seeds[t]} | {cell(vals(t, 'paws', 'segment_spearman'))} | "
                     f"{cell(vals(t, 'paws', 'step_spearman'))} | {cell(vals(t, 'paws', 'within_segment_spearman'))} |")
    weights = weight_table(runs)
    return "\n".join(lines + ([""] + weights if weights else []))


def weight_table(runs: list[dict[str, Any]]) -> list[str]:
    """Each PAWS run's weight by segment start (share of the weight over share of D) and its best
    level's share; none where no run has its split."""
    split = [m for m in runs if m.get("weight_by_start")]
    if not split:
        return []
    bins = split[0]["start_bins"]
    lines = ["**Where each PAWS run put its weight**: by segment start, each bin's share of the weight over its "
             "share of D (below 1: less weight than data there), and the best level's share of the weight (of D):", "",
             f"| task | seed | {' | '.join(bins)} | best level |", "|---|---|" + "---:|" * (len(bins) + 1)]
    for m in sorted(split, key=lambda m: (m["task"], m["seed"])):
        ratios = [f"{w / d:.2f}" if d else "-" for w, d in zip(m["weight_by_start"], m["data_by_start"])]
        lines.append(f"| {m['task']} | {m['seed']} | {' | '.join(ratios)} | "
                     f"{m['weight_by_level'][-1]:.0%} ({m['data_by_level'][-1]:.0%}) |")
    return lines


def paired_lead(runs: list[dict[str, Any]]) -> Optional[tuple[float, float, int]]:
    """PAWS's likelihood correlation minus PAWS-state's, paired by task and seed."""
    by = {(m["task"], m["seed"], m["algo"]): m["likelihood_spearman"] for m in runs}
    diffs = [by[(t, s, "paws")] - by[(t, s, "paws-state")] for (t, s, a) in by
             if a == "paws" and (t, s, "paws-state") in by]
    return mean_2se(diffs) if diffs else None


def figure_runs(runs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The runs Fig. 1 draws: PAWS's, as its table (a PAWS-state run has an advantage model too,
    on the same seed often PAWS's own, and is left out)."""
    return [m for m in runs if m["algo"] == "paws" and "segment_curve" in m]


def figure(runs: list[dict[str, Any]], path: Path) -> bool:
    """Fig. 1 per task (columns): the PAWS advantage model's mean per bin of the expert's rank,
    every seed a line, segments on top and steps below. False where no PAWS run has been measured."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with_model = figure_runs(runs)
    tasks = sorted({m["task"] for m in with_model})
    if not tasks:
        return False
    fig, axes = plt.subplots(2, len(tasks), figsize=(2.6 * len(tasks) + 0.8, 5), squeeze=False, sharey="row")
    for j, task in enumerate(tasks):
        for m in (m for m in with_model if m["task"] == task):
            for i, key in enumerate(("segment_curve", "step_curve")):
                axes[i][j].plot(*m[key], lw=1, label=f"seed {m['seed']}")
        axes[0][j].set_title(task.removesuffix("-v3"), fontsize=9)
        axes[1][j].set_xlabel("expert's rank (share)")
    axes[0][0].set_ylabel("learned A(tau), standardised")
    axes[1][0].set_ylabel("learned A(s, a), standardised")
    most = max(range(len(tasks)), key=lambda j: sum(m["task"] == tasks[j] for m in with_model))
    axes[0][most].legend(fontsize=7)  # on the task with the most seeds, so that every seed is named
    fig.tight_layout()
    tmp = path.with_name(path.stem + ".tmp" + path.suffix)
    fig.savefig(tmp, dpi=90)
    plt.close(fig)
    os.replace(tmp, path)
    return True


def main(argv: Optional[list[str]] = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--results", type=Path, required=True, help="a reproduction's results.json")
    ap.add_argument("--out", type=Path, required=True, help="where credit.json and credit.png go")
    ap.add_argument("--page", type=Path, help="a docs page whose credit block is rewritten")
    args = ap.parse_args(argv)
    if not args.results.is_file():
        ap.error(f"--results {args.results}: no such file")
    from storage import paths

    rows = json.loads(args.results.read_text())
    args.out.mkdir(parents=True, exist_ok=True)
    runs, gone = measured(rows, args.out / "credit.json", paths.data_dir())
    text = tables(runs) if runs else "No PAWS or PAWS-state run has finished yet."
    if gone:
        text += (f"\n\nNot measured, their run folders are not in this data folder (made again on another machine): "
                 f"{', '.join(gone)}.")
    if figure(runs, args.out / "credit.png") and not args.out.is_absolute():  # a repository path: docs/hooks.py's pictures
        text += f"\n\n![Fig. 1 from these runs](../{args.out.as_posix()}/credit.png)"
    if args.page is not None:
        write_block(args.page, "credit", text)
    print(text)


if __name__ == "__main__":
    main()
