"""PAWS's weighting with the oracle's own scores in place of the learned advantage model.

    PAWS_DATA_DIR=paws-repro python -m experiments.diagnostics --dataset 2 \
        --checkpoint trainer/behaviour/checkpoints/drawer-open-v3/actor_000057500.pt --score centred

Scores every segment of a dataset with the expert SAC checkpoint, per step:
- `raw`: log pi*(a_t|s_t), the expert oracle's score;
- `centred`: log pi*(a_t|s_t) - E_{a ~ pi*(.|s_t)} log pi*(a|s_t) (16 independent draws a state,
  the estimate the README's numbers come from), the advantage oracle's score; the teacher itself
  uses `SACPolicy.expected_log_prob`, the same 16 draws at every state, so that equal states tie.
- `learned` (`--run FOLDER` instead of `--checkpoint`): a finished PAWS run's own advantage model,
  the scores its policy step was weighted by (`experiments.credit.learned_advantage`).
Then PAWS's weights (Eq. 5-9, the run's `target_neff`) from those scores, their share by segment
start and by behaviour level beside the data's share (`trainer.learn.inspect.shares`, the split
`paws inspect weights` prints for a run's own weights), and (without `--no-train`) PAWS's policy
step on them with the default policy, steps and evaluation. With the oracle's scores no labels and
no advantage model are involved: what it measures is the weighting itself, given perfect knowledge
of the oracle.
With `--score learned` and `--checkpoint` both, the learned segment scores are also ranked
against the expert's (`raw`) within each level (Spearman's r, `rank_agreement`): how well the
advantage model orders the segments that a level's share of the weight is spread over.
`--best-level` replaces the weights by the best level's segments alone, each weighted alike (BC on
the best level: what a weighting that found the best level and nothing else would give; no
segment is scored for it, so it needs no `--checkpoint` unless `--by-start` asks for scores);
`--all-levels` weights every segment of D alike (BC through PAWS's own policy step, whose
learning rate is 3e-4 where BC's is 1e-4). `--steps` sets the policy step's number of steps, and
its return is also summarised at every multiple of 20 000 steps (the CPU preset's number), so one
long run tells whether more steps imitate the weighted data better (the learning rate is constant,
so its first 20 000 steps are those of a run of 20 000).
`--out FOLDER` (a new folder) keeps the policy step's metrics and final policy there, as a run's
folder holds them (`checkpoints/policy.pt`), for `experiments.policy_fit --run FOLDER`.
`--seed` sets the policy step's seed (initialisation, batches, evaluation layouts) and the shuffle's.
`--shuffle-within level` permutes the weights among each level's segments before the policy step:
every level keeps its share of the weight and n_eff is unchanged, but which segments of a level get
it is left to chance, which separates how much a weighting gives each level from how it chooses
within one. `--shuffle-within level-start` permutes them only among the segments of one level whose
starts fall in one of the start bins, so the weight's split by start is kept as well.
`--by-start` prints, for each level and start bin, the mean segment score in standard units over D
(the learned model's beside the expert's, where both are given): where a score puts one level above
another at one part of an episode. With a checkpoint it also prints how well the episode's state
alone tells the best level from the others at each part of the episode: the held-out accuracy of a
logistic regression on the states of one step bin (`STEP_BINS`), fit on half of the episodes and
tested on the other half.

    PAWS_DATA_DIR=paws-table2 python -m experiments.diagnostics --dataset 1 --score learned \
        --run paws-table2/runs/<a PAWS run> --target-neff 0.3 --shuffle-within level
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from trainer.learn.evaluation import summarise_by_budget
from trainer.learn.inspect import START_BINS, bin_name, shares, start_edges


def per_step_scores(obs: np.ndarray, action: np.ndarray, checkpoint: str, score: str) -> np.ndarray:
    """(K, T, D_obs), (K, T, D_act) -> (K, T)."""
    from trainer.behaviour.policies import SACPolicy

    policy = SACPolicy(checkpoint)
    k, t, d = obs.shape
    flat = obs.reshape(-1, d)
    lp = policy.log_prob(flat, action.reshape(k * t, -1))
    if score == "centred":
        mean, log_std = policy._dist(flat)
        mu, sd = mean.numpy().astype(np.float64), np.exp(log_std.numpy().astype(np.float64))
        rng = np.random.default_rng(0)
        expected = np.zeros(len(flat))
        for _ in range(16):
            expected += policy.log_prob(flat, np.tanh(mu + sd * rng.standard_normal(mu.shape))) / 16
        lp = lp - expected
    return lp.reshape(k, t)


STEP_BINS = (0, 16, 32, 64, 96, 128, 160, 192, 10**9)
"""Edges of the step bins, in steps from the episode's start, that `state_separability` splits by."""


def start_bin(start: np.ndarray) -> np.ndarray:
    """The index of the start bin (`START_BINS`) each segment start falls in."""
    return np.searchsorted(START_BINS, start, side="right") - 1


def mean_by_level_start(scores: np.ndarray, level: np.ndarray, start: np.ndarray) -> dict[int, list[float]]:
    """(K,) segment scores in standard units over D; their mean within each level and start bin
    (`START_BINS`), a list over the bins for each level (nan for an empty bin)."""
    z = (scores - scores.mean()) / scores.std()
    bins = start_bin(start)

    def mean(inside: np.ndarray) -> float:
        return round(float(z[inside].mean()), 2) if inside.any() else float("nan")

    return {int(lv): [mean((level == lv) & (bins == b)) for b in range(len(START_BINS) - 1)]
            for lv in np.unique(level)}


def state_separability(obs: np.ndarray, best: np.ndarray, episode: np.ndarray, start: np.ndarray,
                       seed: int = 0, max_states: int = 20000) -> list[tuple[float, float]]:
    """How well a step's state alone tells the best level's segments from the others, per step bin
    (`STEP_BINS`, the step's place in its episode): (held-out accuracy, the majority class's share)
    of a logistic regression fit on the bin's states from half of D's episodes (drawn once) and
    tested on those from the other half (at most `max_states` states each; nan where a bin lacks
    states of either kind).
    obs (K, T, D); best, episode, start (K,)."""
    from sklearn.linear_model import LogisticRegression

    k, t, d = obs.shape
    states, label = obs.reshape(-1, d), np.repeat(best, t)
    step, ep = (start[:, None] + np.arange(t)).reshape(-1), np.repeat(episode, t)
    rng = np.random.default_rng(seed)
    test_ep = rng.permutation(np.unique(episode))[: len(np.unique(episode)) // 2]
    held = np.isin(ep, test_ep)
    out = []
    for lo, hi in zip(STEP_BINS[:-1], STEP_BINS[1:]):
        inside = (step >= lo) & (step < hi)
        fit, test = (rng.permutation(np.flatnonzero(inside & ~held))[:max_states],
                     rng.permutation(np.flatnonzero(inside & held))[:max_states])
        if len(test) == 0 or len(np.unique(label[fit])) < 2:
            out.append((float("nan"), float("nan")))  # no states here, or only one kind of them
            continue
        clf = LogisticRegression(max_iter=1000).fit(states[fit], label[fit])
        share = float(label[test].mean())
        out.append((round(float(clf.score(states[test], label[test])), 3), round(max(share, 1 - share), 3)))
    return out


def shuffled_within(weights: np.ndarray, group: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """(K, T) segment weights with the rows of each group (a level) permuted among themselves."""
    out = weights.copy()
    for g in np.unique(group):
        rows = np.flatnonzero(group == g)
        out[rows] = weights[rng.permutation(rows)]
    return out


def rank_agreement(scores: np.ndarray, reference: np.ndarray, group: np.ndarray) -> dict[str, float]:
    """Spearman's r of two (K,) segment scores within each group (a level), and over all segments."""
    from experiments.credit import spearman

    out = {f"L{g}": round(spearman(scores[group == g], reference[group == g]), 3) for g in np.unique(group)}
    return {**out, "all": round(spearman(scores, reference), 3)}


def best_level_weights(level: np.ndarray, t: int) -> np.ndarray:
    """(K, T) weights: 1 on every step of the best level's segments, 0 elsewhere."""
    return np.repeat((level == level.max()).astype(np.float64)[:, None], t, axis=1)


def shuffle_groups(within: str, level: np.ndarray, start: np.ndarray) -> np.ndarray:
    """The group of each segment that `--shuffle-within` permutes weights in: its level, or its level
    and the start bin (`trainer.learn.inspect.START_BINS`) its start falls in."""
    if within == "level":
        return level
    return level * len(START_BINS) + start_bin(start)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dataset", type=int, required=True)
    ap.add_argument("--checkpoint", help="the expert SAC actor (the best level's), for --score raw or centred")
    ap.add_argument("--run", type=Path, help="a finished PAWS run's folder, for --score learned")
    ap.add_argument("--score", choices=["raw", "centred", "learned"], default="raw")
    ap.add_argument("--target-neff", type=float, default=0.1)
    ap.add_argument("--shuffle-within", choices=["level", "level-start"],
                    help="permute the weights among each level's segments, or each level's in one start bin "
                         "(with --seed), before the policy step")
    alike = ap.add_mutually_exclusive_group()
    alike.add_argument("--best-level", action="store_true",
                       help="weight the best level's segments alike and the others not at all")
    alike.add_argument("--all-levels", action="store_true",
                       help="weight every segment of D alike (BC, through PAWS's policy step and learning rate)")
    ap.add_argument("--steps", type=int, help="policy steps (default: the algorithm's own)")
    ap.add_argument("--out", type=Path, help="a new folder for the policy step's metrics and final policy")
    ap.add_argument("--seed", type=int, default=0, help="the policy step's and the shuffle's seed")
    ap.add_argument("--no-train", action="store_true", help="only the weights' shares")
    ap.add_argument("--by-start", action="store_true",
                    help="also the mean segment score by level and start bin, and the states' separability")
    args = ap.parse_args()
    if args.score == "learned" and not (args.run and (args.run / "checkpoints" / "advantage.pt").is_file()):
        ap.error(f"--score learned needs --run, a PAWS run's folder with checkpoints/advantage.pt (got {args.run})")
    scoring = not (args.best_level or args.all_levels) or args.by_start  # weights alike need no scores
    if scoring and args.score != "learned" and not args.checkpoint:
        ap.error(f"--score {args.score} needs --checkpoint, the expert SAC actor")

    from storage import db
    from storage.datasets import get_dataset, segment_arrays
    from trainer.algos import paws
    from trainer.learn import data as offline
    from trainer.learn.config import build
    from trainer.learn.maths import n_eff
    from trainer.learn.metrics import Tracker
    from trainer.learn.policy import PolicyFitter, setup

    if args.out is not None and args.out.exists() and any(args.out.iterdir()):
        ap.error(f"--out must be a new or empty folder, {args.out} holds files")
    if args.steps is not None and args.steps < 1:
        ap.error(f"--steps must be at least 1, got {args.steps}")
    cfg = build(paws.Config, {"data": {"dataset_id": args.dataset}, "target_neff": args.target_neff,
                              "runtime": {"threads": 1}, "seed": args.seed}
                | ({"steps": args.steps} if args.steps else {}))
    device = setup(cfg.runtime, cfg.seed)
    data = offline.load(cfg.data, cfg.seed)
    with db.session() as s:
        meta = segment_arrays(get_dataset(s, args.dataset), ())
    expert = None
    if scoring and args.score == "learned":
        from experiments.credit import learned_advantage

        scores, cfg.gamma = learned_advantage(args.run, data.obs, data.action, bf16=False)
        if args.checkpoint:
            expert = per_step_scores(data.obs, data.action, args.checkpoint, "raw")
            print("learned against the expert's segment scores, Spearman's r by level",
                  rank_agreement(scores.sum(1), expert.sum(1), meta["level"]))
    elif scoring:
        scores = per_step_scores(data.obs, data.action, args.checkpoint, args.score)
    if args.by_start:
        compared = {args.score: scores} | ({"raw": expert} if expert is not None else {})
        discount = cfg.gamma ** np.arange(data.obs.shape[1])
        print("start bins        ", [bin_name(lo, hi) for lo, hi in start_edges()])
        for name, sc in compared.items():
            for lv, row in mean_by_level_start((sc * discount).sum(1), meta["level"], meta["start"]).items():
                print(f"{name} score, L{lv} (SD units over D)", row)
        if args.checkpoint:
            best = meta["level"] == meta["level"].max()
            print("step bins         ", [f"{lo}-{hi - 1}" if hi < STEP_BINS[-1] else f"{lo}+"
                                         for lo, hi in zip(STEP_BINS[:-1], STEP_BINS[1:])])
            print("state tells the best level (held-out accuracy, majority share)",
                  state_separability(data.obs, best, meta["episode"], meta["start"], args.seed))
    if args.best_level:
        weights, stats = best_level_weights(meta["level"], data.obs.shape[1]), {}
    elif args.all_levels:
        weights, stats = np.ones(data.obs.shape[:2]), {}
    else:
        weights, stats = paws.segment_weights(scores, cfg)
    if args.shuffle_within:
        groups = shuffle_groups(args.shuffle_within, meta["level"], meta["start"])
        weights = shuffled_within(weights, groups, np.random.default_rng(args.seed))
    w = weights[:, 0]
    edges = start_edges()
    levels = sorted(set(meta["level"].tolist()))
    weighted_by = ("the best level alone" if args.best_level else "every level alike" if args.all_levels
                   else f"{args.score} weights")
    print(f"{weighted_by}, n_eff {n_eff(w):.0f} of {len(w)} segments")
    print("start bins        ", [bin_name(lo, hi) for lo, hi in edges])
    print("weight by start   ", shares(w, meta["start"], edges))
    print("data by start     ", shares(np.ones_like(w), meta["start"], edges))
    print("weight by level   ", shares(w, meta["level"], [(lv, lv + 1) for lv in levels]))
    if args.no_train:
        return
    tracker = Tracker(args.out)
    fitter = PolicyFitter(data, cfg.policy, cfg.eval, cfg.runtime, tracker, device, cfg.seed, cfg.steps)
    fitter.run(fitter.weighted_mle_loss(weights), cfg.steps, cfg.policy.batch_segments * data.obs.shape[1])
    summary = fitter.finish(stats).summary
    budget = paws.Config.steps  # the CPU preset's policy steps
    for upto, at in summarise_by_budget(tracker.history.get("eval/return", []), budget).items():
        print(f"return over the first {upto} steps: max smoothed {at['max_smoothed']:.1f}, last {at['last']:.1f}")
    shuffled = f" shuffled within {args.shuffle_within}" if args.shuffle_within else ""
    print(f"policy (seed {args.seed}) on {weighted_by}{shuffled}: success max smoothed "
          f"{summary['eval/success_rate/max_smoothed']:.2f}, last {summary['eval/success_rate/last']:.2f}; "
          f"return max smoothed {summary['eval/return/max_smoothed']:.1f}, last {summary['eval/return/last']:.1f}")


if __name__ == "__main__":
    main()
