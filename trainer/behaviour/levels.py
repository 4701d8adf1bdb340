"""Behaviour levels from one SAC run: four checkpoints in the paper's success bands (Table 8).

`select_levels` reads a run's `checkpoints.json` (written by `trainer.behaviour.sac`) and picks,
worst first, one checkpoint per band: success <= 15 %, 30-50 %, 60-80 % and >= 90 %, at increasing
steps (each level comes later in training than the one before). L0-L2 take the earliest checkpoint
of their band after the level before, L3 the best one after L2 (success, then return).

A checkpoint's 50-episode success rate has a standard error of about 7 points at 50 %, and the best
of several such reads overstates its checkpoint (sweep-into's L3 read 92 % over 50 episodes and gave
85 % over its dataset's 250). So `confirm_levels` measures each selected checkpoint again over
fresh episodes (`CONFIRM_EPISODES`, seeds no checkpoint evaluation uses), selects again with the
confirmed rates in place of the first reads, and repeats until every selected level is confirmed.
Confirmations are kept in the run's `confirmations.json`, so a selection resumes where it stopped.

Locomotion has no success: there a checkpoint's score is its return as a share of the run's best
checkpoint return (negative returns count as 0), and the same four bands and rules apply to that
share (`score_key`). The run should go on until its best return reaches the best return that the
paper's Table 2 reports for the task (`RETURN_TARGETS`), so that the data hold behaviour as good as
the paper's best methods'; `levels_found` is the stop rule that says when a run has its levels.

`write_manifest` records the levels with the training command; `ship` copies the four actor files
and the manifest into `trainer/behaviour/checkpoints/<task>/`, the checkpoints this repository ships.

A run that outlasts its machine travels as a `snapshot`: its state without the replay buffers and
only the actors a selection may still take (`snapshot_steps`); resumed, it refills its buffer
(`trainer.behaviour.sac`), and the manifest says at which steps it did.
"""

from __future__ import annotations

import json
import math
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any, Optional

from trainer.behaviour.actor import write_json
from trainer.sim.envs import METAWORLD_TASKS

BANDS: tuple[tuple[float, float], ...] = ((0.0, 0.15), (0.30, 0.50), (0.60, 0.80), (0.90, 1.0))
MIN_EVAL_EPISODES = 50
SHIPPED_DIR = Path(__file__).resolve().parent / "checkpoints"
MANIFEST = "manifest.json"
CONFIRMATIONS = "confirmations.json"
CONFIRM_EPISODES = 200
CONFIRM_CHUNK = 50  # episodes stepped in lockstep (each holds an env)
MEASURED = ("success_rate", "mean_return", "episodes")
# The best method's return at 500 preferences in the paper's Table 2 (250 steps): a locomotion run's best
# level must reach it for the table to mean anything.
RETURN_TARGETS: dict[str, float] = {"HalfCheetah-v5": 1630.0, "Hopper-v5": 637.0, "Walker2d-v5": 1023.0}


class LevelsNotFound(ValueError):
    """The run has no checkpoint in some band (yet): train longer or checkpoint more often."""


def score_key(task: str) -> str:
    """What a task's bands are over: success on MetaWorld, the share of the run's best return elsewhere."""
    return "success_rate" if task in METAWORLD_TASKS else "return_share"


def _in_band(entry: dict[str, Any], band: tuple[float, float], key: str = "success_rate") -> bool:
    return _distance(entry[key], band) <= 1e-9


def select_levels(index: list[dict[str, Any]], min_episodes: int = MIN_EVAL_EPISODES,
                  bands: tuple[tuple[float, float], ...] = BANDS, min_step: int = 0,
                  key: str = "success_rate", closest: bool = False, passed_after: int = 0) -> list[dict[str, Any]]:
    """Four checkpoint entries, worst first, one per band, at increasing steps.

    With `closest`, where no such four exist (a run that spent its budget without reaching a band),
    the levels are the four checkpoints at increasing steps and of non-decreasing scores nearest
    their bands (`nearest_levels`), each outside its band marked `outside_band` (the manifest then
    says so); LevelsNotFound only where no four such checkpoints exist. With `passed_after` (steps),
    the nearest levels are taken only where each level outside its band is in a band the run has
    passed (`passed_bands`: every checkpoint of the last `passed_after` steps scores above it, so
    training on would not fill it); those are marked `passed_band` too.

    `key` is the score the bands are over: `success_rate`, or `return_share` (each entry's mean return,
    0 if negative, over the best mean return among the entries that count; added to the entries).

    Checkpoints whose actor a snapshot left out (`dropped`) do not count.
    Only checkpoints after `min_step` count: `write_manifest` passes the run's `learning_starts`,
    since an actor saved before any learning is its random initialisation, not a stage of training.
    The one exception, on locomotion (`return_share`): where no later checkpoint is in the bottom
    band (Hopper's first learned checkpoint has a third of the run's best return), the last actor
    saved before learning started is L0, marked `untrained`.

    L1-L2: the earliest checkpoint of its band that comes after the level before (greedy, so the
    earliest such sequence; it leaves the most room for the later levels); L0: the latest
    checkpoint of the bottom band before L1, the most experienced of the poor policies (the paper's
    L0s have returns well above a random policy's, e.g. door-open 462 at 30k steps; an actor a few
    thousand steps in acts almost at random); L3: the best checkpoint in the top band after L2
    (highest success, then return, then the earliest)."""
    counted = sorted((e for e in index if "success_rate" in e and e.get("episodes", 0) >= min_episodes
                      and not e.get("dropped")), key=lambda e: e["step"])
    entries = [e for e in counted if e["step"] > min_step]
    if key == "return_share" and entries:
        best = max(e["mean_return"] for e in entries)
        counted = [{**e, "return_share": max(e["mean_return"], 0.0) / best if best > 0 else 0.0} for e in counted]
        entries = [e for e in counted if e["step"] > min_step]
    if key == "return_share" and entries and not any(_in_band(e, bands[0], key) for e in entries):
        # a locomotion run past the bottom band at its first learned checkpoint: the actor it had
        # before learning started is L0 (the manifest says so)
        floor = [e for e in counted if e["step"] <= min_step and _in_band(e, bands[0], key)]
        if floor:
            entries = [{**floor[-1], "untrained": True}, *entries]
    chosen: list[dict[str, Any]] = []
    for b, band in enumerate(bands):
        after = chosen[-1]["step"] if chosen else None
        later = [e for e in entries if after is None or e["step"] > after]
        candidates = [e for e in later if _in_band(e, band, key)]
        if not candidates and (closest or passed_after) and len(entries) >= len(bands):
            nearest = nearest_levels(entries, bands, key)
            if closest:
                return nearest
            passed = passed_bands(entries, bands, key, passed_after)
            if all(i in passed for i, e in enumerate(nearest) if e.get("outside_band")):
                return [{**e, "passed_band": True} if e.get("outside_band") else e for e in nearest]
        if not candidates:
            raise LevelsNotFound(_missing(entries, bands, b, after, key))
        last = b == len(bands) - 1
        chosen.append(max(candidates, key=lambda e: (e[key], e["mean_return"], -e["step"]))
                      if last else candidates[0])
    # any bottom-band checkpoint before L1 leaves L1 (the earliest after it) and so the rest the same
    poor = [e for e in entries if e["step"] < chosen[1]["step"] and _in_band(e, bands[0], key)]
    if poor:
        chosen[0] = poor[-1]
    return chosen


def passed_bands(entries: list[dict[str, Any]], bands: tuple[tuple[float, float], ...], key: str,
                 window: int) -> set[int]:
    """The bands below the top one that every checkpoint of the last `window` steps scores above
    (`entries` in step order, spanning at least `window` steps): a run whose curve jumped over such
    a band is not going to fill it by training on (peg-insert went from 16 % to 52 % in one
    checkpoint and stayed above 50 %)."""
    if window <= 0 or not entries or entries[0]["step"] > entries[-1]["step"] - window:
        return set()
    low = min(e[key] for e in entries if e["step"] > entries[-1]["step"] - window)
    return {b for b, (_, hi) in enumerate(bands[:-1]) if low > hi + 1e-9}


def nearest_levels(entries: list[dict[str, Any]], bands: tuple[tuple[float, float], ...] = BANDS,
                   key: str = "success_rate") -> list[dict[str, Any]]:
    """One checkpoint a band at increasing steps (`entries` in step order) and of scores that do not
    decrease from level to level, whose summed distance from their bands is least; those outside
    their band are marked `outside_band`. So a top band that no checkpoint reaches takes a best
    checkpoint and the bands below it earlier, weaker ones: never a worse L3 after the first
    checkpoint of a lower band took the best. Among sequences as near: L3 the higher score (then the
    earlier), then L2 and L1 the earliest, L0 the latest (as in `select_levels`)."""
    n, m = len(entries), len(bands)
    score = [e[key] for e in entries]
    dist = [[_distance(x, band) for x in score] for band in bands]

    def before(i: int) -> list[int]:  # the checkpoints a level at i may follow
        return [j for j in range(i) if score[j] <= score[i]]

    # least[b][i]: the least summed distance of levels 0..b with level b at entries[i]
    least = [dist[0][:]]
    for b in range(1, m):
        least.append([dist[b][i] + min((least[b - 1][j] for j in before(i)), default=math.inf) for i in range(n)])
    total = min(least[-1], default=math.inf)
    if not math.isfinite(total):
        raise LevelsNotFound(f"no {m} of the {n} evaluated checkpoints have scores that do not decrease in training order")
    eps = 1e-9
    top = max((i for i in range(n) if least[-1][i] <= total + eps), key=lambda i: (score[i], -i))
    picks, need = [top], total
    for b in range(m - 2, -1, -1):
        need -= dist[b + 1][picks[-1]]
        fits = [j for j in before(picks[-1]) if least[b][j] <= need + eps]
        picks.append(fits[-1] if b == 0 else fits[0])
    picks.reverse()
    return [{**entries[i], "outside_band": True} if dist[b][i] > eps else entries[i] for b, i in enumerate(picks)]


def _distance(score: float, band: tuple[float, float]) -> float:
    lo, hi = band
    return max(lo - score, score - hi, 0.0)


def levels_found(task: str, min_episodes: int = MIN_EVAL_EPISODES, min_step: int = 0,
                 confirmed: Callable[[], dict[int, dict[str, Any]]] = dict,
                 return_target: Optional[float] = None, passed_after: int = 0) -> Callable[[list[dict[str, Any]]], bool]:
    """The stop rule for `train_sac(stop=...)`: True once four levels can be selected from the index (with
    the measurements `confirmed()` returns in place of their first reads, so that a run whose candidates
    failed their confirmation goes on until a new one appears; with `passed_after`, a band the run has
    passed takes its nearest checkpoint, as `select_levels` says) and, where `return_target` is given,
    the run's best return reaches it."""
    key = score_key(task)

    def found(index: list[dict[str, Any]]) -> bool:
        index = with_confirmations(index, confirmed())
        if return_target is not None and max((e.get("mean_return", float("-inf")) for e in index),
                                             default=float("-inf")) < return_target:
            return False
        try:
            select_levels(index, min_episodes, min_step=min_step, key=key, passed_after=passed_after)
        except LevelsNotFound:
            return False
        return True

    return found


def with_confirmations(index: list[dict[str, Any]], confirmed: dict[int, dict[str, Any]]) -> list[dict[str, Any]]:
    """The index with each confirmed checkpoint's measurement in place of its first read (kept as `screen`)."""
    out = []
    for e in index:
        c = confirmed.get(e["step"])
        out.append(e if c is None else {**e, **{k: c[k] for k in MEASURED},
                                        "screen": {k: e[k] for k in MEASURED if k in e}})
    return out


def confirm_levels(index: list[dict[str, Any]], measure: Callable[[dict[str, Any]], dict[str, Any]],
                   confirmed: Optional[dict[int, dict[str, Any]]] = None,
                   save: Callable[[dict[int, dict[str, Any]]], None] = lambda c: None,
                   min_episodes: int = MIN_EVAL_EPISODES, min_step: int = 0,
                   key: str = "success_rate", closest: bool = False, passed_after: int = 0) -> list[dict[str, Any]]:
    """Select, measure every selected checkpoint not yet confirmed (`measure(entry)` returns
    success_rate, mean_return and episodes over fresh episodes; `save` is called after each), and
    select again with those measurements, until the selected four are all confirmed. Each round
    confirms at least one more checkpoint, so it ends; a checkpoint whose confirmation leaves its
    band gives way to the next candidate, or to LevelsNotFound if none is left."""
    confirmed = dict(confirmed or {})
    while True:
        levels = select_levels(with_confirmations(index, confirmed), min_episodes, min_step=min_step, key=key,
                               closest=closest, passed_after=passed_after)
        todo = [e for e in levels if e["step"] not in confirmed]
        if not todo:
            return levels
        for e in todo:
            m = measure(e)
            confirmed[e["step"]] = {k: m[k] for k in MEASURED}
            save(confirmed)


def checkpoint_measure(folder: Path, task: str, horizon: int, seed: int,
                       episodes: int = CONFIRM_EPISODES) -> Callable[[dict[str, Any]], dict[str, Any]]:
    """`measure` for `confirm_levels`: the checkpoint's stochastic actor over `episodes` fresh
    episodes (seeds CONFIRM_SEED_BASE + i), in lockstep chunks of CONFIRM_CHUNK."""
    import numpy as np

    from trainer.behaviour.actor import load_actor
    from trainer.behaviour.sac import CONFIRM_SEED_BASE, Evaluator

    def measure(entry: dict[str, Any]) -> dict[str, Any]:
        actor, _ = load_actor(Path(folder) / entry["path"])
        success = ret = 0.0
        for start in range(0, episodes, CONFIRM_CHUNK):
            n = min(CONFIRM_CHUNK, episodes - start)
            ev = Evaluator(task, n, horizon, seed_base=CONFIRM_SEED_BASE + start)
            try:
                r = ev(actor, np.random.default_rng([seed, entry["step"], 1, start]))
            finally:
                ev.close()
            success, ret = success + r["success_rate"] * n, ret + r["mean_return"] * n
        return {"success_rate": success / episodes, "mean_return": ret / episodes, "episodes": episodes}

    return measure


def _missing(entries: list[dict[str, Any]], bands: tuple[tuple[float, float], ...], b: int,
             after: Optional[int] = None, key: str = "success_rate") -> str:
    lo, hi = bands[b]
    where = f" after step {after}" if after is not None else ""
    curve = ", ".join(f"{e['step']}:{e[key]:.2f}" for e in entries[-12:])
    return (f"no checkpoint with {key.replace('_', ' ')} in [{lo:.2f}, {hi:.2f}]{where} among {len(entries)} evaluated "
            f"checkpoints (last: {curve or 'none'}); train longer or checkpoint more often")


def manifest_for(folder: Path, levels: list[dict[str, Any]], command: str, cfg: dict[str, Any],
                 index: list[dict[str, Any]], passed_after: int = 0) -> dict[str, Any]:
    """The manifest of `levels`, selected from the run's checkpoint `index` under its config `cfg`
    (`passed_after`: the window by which a band counted as passed, `select_levels`)."""
    key = score_key(cfg["task"])
    last = max((e["step"] for e in index), default=0)

    def level(i: int, e: dict[str, Any]) -> dict[str, Any]:
        out = {"level": i, "step": e["step"], "path": Path(e["path"]).name, "success_rate": e["success_rate"],
               "mean_return": e["mean_return"], "eval_episodes": e["episodes"]}
        if key != "success_rate":
            out[key] = e[key]
        if "screen" in e:  # the confirmed measurement above; the checkpoint evaluation's here
            out["screen"] = e["screen"]
        return out

    exceptions = [{"level": i, "why": f"no checkpoint's {key.replace('_', ' ')} in [{BANDS[i][0]:.2f}, {BANDS[i][1]:.2f}] "
                                      f"after L{i - 1} within {last} steps; the nearest, {e[key]:.3f}, is shipped"
                                      + (f" (the run passed the band: every checkpoint of its last {passed_after} "
                                         "steps is above it)" if e.get("passed_band") else "")}
                  for i, e in enumerate(levels) if e.get("outside_band")]
    exceptions += [{"level": i, "why": f"no checkpoint after learning started (step {cfg.get('learning_starts', 0)}) "
                                       f"has a {key.replace('_', ' ')} in [{BANDS[i][0]:.2f}, {BANDS[i][1]:.2f}]; "
                                       f"L{i} is the actor saved before learning started"}
                   for i, e in enumerate(levels) if e.get("untrained")]
    target = RETURN_TARGETS.get(cfg["task"])
    notes = {}
    refills = read_json(Path(folder) / "state" / "progress.json", {}).get("refills", [])
    if refills:
        notes["refill_note"] = (f"the run was resumed from a snapshot without its replay buffers at step(s) "
                                f"{', '.join(str(r) for r in refills)}: each time its online buffer was refilled with "
                                f"{cfg.get('learning_starts', 0)} steps of the policy it had before updates went on")
    if target is not None and levels[3]["mean_return"] < target:
        notes["return_target_note"] = (f"the best level's return {levels[3]['mean_return']:.0f} is below the target "
                                       f"{target:.0f} (the paper's best method, Table 2) after {last} steps")
    return {
        "format": "paws-behaviour-levels-1",
        "task": cfg["task"],
        "seed": cfg["seed"],
        # the run folder is this machine's: shipped manifests name it by a placeholder
        "command": command.replace(str(Path(folder).resolve()), "RUN_DIR").replace(str(folder), "RUN_DIR"),
        "config": cfg,
        "bands": [list(b) for b in BANDS],
        "selected_by": key,
        "levels": [level(i, e) for i, e in enumerate(levels)],
        # how far the run went and the wall time its training and checkpoint evaluations took
        "trained": {"steps": last, "wall_s": max((e.get("wall_s", 0.0) for e in index), default=0.0)},
        **({"exceptions": exceptions} if exceptions else {}),
        **notes,
    }


_REQUIRED = object()


def read_json(path: Path, default: Any = _REQUIRED) -> Any:
    """The JSON in `path`, or `default` where there is no such file (FileNotFoundError without one);
    a file that is not valid JSON raises ValueError naming it (a run may be cut off mid-write)."""
    if not path.is_file():
        if default is _REQUIRED:
            raise FileNotFoundError(f"{path} does not exist")
        return default
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise ValueError(f"{path} is not valid JSON ({e})") from None


def load_confirmations(folder: Path) -> dict[int, dict[str, Any]]:
    return {int(c["step"]): {k: c[k] for k in MEASURED} for c in read_json(Path(folder) / CONFIRMATIONS, [])}


def save_confirmations(folder: Path, confirmed: dict[int, dict[str, Any]]) -> None:
    write_json(Path(folder) / CONFIRMATIONS, [{"step": s, **confirmed[s]} for s in sorted(confirmed)])


def write_manifest(folder: Path, command: str, min_episodes: int = MIN_EVAL_EPISODES,
                   confirm_episodes: int = CONFIRM_EPISODES,
                   measure: Optional[Callable[[dict[str, Any]], dict[str, Any]]] = None,
                   report: Callable[[str], None] = lambda msg: None, closest: bool = False,
                   passed_after: int = 0) -> dict[str, Any]:
    """Select the levels of the run in `folder` and write `folder/manifest.json` (`closest`,
    `passed_after`: see `select_levels`; the manifest's `exceptions` name each level outside its band). With
    `confirm_episodes` > 0 the levels are confirmed (`confirm_levels`) by `measure`, by default
    the checkpoint's actor over that many fresh episodes; `confirm_episodes=0` selects on the
    checkpoint evaluations alone."""
    folder = Path(folder)
    index = read_json(folder / "checkpoints.json")
    cfg = read_json(folder / "config.json")
    min_step = int(cfg.get("learning_starts", 0))
    if confirm_episodes > 0:
        measure = measure or checkpoint_measure(folder, cfg["task"], int(cfg["horizon"]), int(cfg["seed"]),
                                                confirm_episodes)

        def measured(entry: dict[str, Any]) -> dict[str, Any]:
            m = measure(entry)
            report(f"confirmed step {entry['step']}: success {m['success_rate']:.3f}, return {m['mean_return']:.1f} "
                   f"over {m['episodes']} episodes (checkpoint evaluation {entry['success_rate']:.2f}, "
                   f"{entry['mean_return']:.1f} over {entry['episodes']})")
            return m

        kept = {s: c for s, c in load_confirmations(folder).items() if c["episodes"] == confirm_episodes}
        levels = confirm_levels(index, measured, kept,
                                lambda c: save_confirmations(folder, c), min_episodes, min_step, score_key(cfg["task"]),
                                closest, passed_after)
    else:
        levels = select_levels(index, min_episodes, min_step=min_step, key=score_key(cfg["task"]), closest=closest,
                               passed_after=passed_after)
    manifest = manifest_for(folder, levels, command, cfg, index, passed_after)
    write_json(folder / MANIFEST, manifest)
    return manifest


PACE_CHECKPOINTS = 10  # the recent pace is over this many checkpoint intervals


def run_status(folder: Path) -> dict[str, Any]:
    """Where a SAC run in `folder` stands, from its files alone (it may be training now): its step
    against its budget, its training time and recent pace, its best checkpoint (and, on locomotion,
    whether that reaches the return target), the levels selected from its checkpoint evaluations with
    the confirmations so far in place (or the band still missing, and the nearest levels, which
    `--nearest-at-budget` takes once the budget is spent), and whether its manifest is written.

    Raises FileNotFoundError where `folder` holds no SAC run (no config.json)."""
    folder = Path(folder)
    if not (folder / "config.json").is_file():
        raise FileNotFoundError(f"{folder} is not a SAC run folder (it has no config.json)")

    cfg = read_json(folder / "config.json")
    task, key = cfg["task"], score_key(cfg["task"])
    index = read_json(folder / "checkpoints.json", [])
    step = read_json(folder / "state" / "progress.json", {"step": 0})["step"]
    step = max([step, *(e["step"] for e in index)])
    confirmed = load_confirmations(folder)
    scored = with_confirmations(index, confirmed)
    out: dict[str, Any] = {"folder": str(folder), "task": task, "seed": cfg["seed"], "step": step,
                           "steps": cfg["steps"], "checkpoints": len(index), "score": key,
                           "wall_s": max((e.get("wall_s", 0.0) for e in index), default=0.0),
                           "confirmed": len(confirmed), "manifest": (folder / MANIFEST).is_file()}
    timed = [e for e in index if "wall_s" in e][-(PACE_CHECKPOINTS + 1):]
    if len(timed) > 1 and timed[-1]["wall_s"] > timed[0]["wall_s"]:
        out["steps_per_s"] = (timed[-1]["step"] - timed[0]["step"]) / (timed[-1]["wall_s"] - timed[0]["wall_s"])
        out["eta_s"] = max(cfg["steps"] - step, 0) / out["steps_per_s"]
    evaluated = [e for e in scored if "success_rate" in e]
    if evaluated:
        best = max(evaluated, key=lambda e: (e["success_rate"], e["mean_return"]) if key == "success_rate"
                   else (e["mean_return"],))
        out["best"] = {k: best[k] for k in ("step", "success_rate", "mean_return", "episodes")}
    target = RETURN_TARGETS.get(task)
    if target is not None:
        out["return_target"] = target
        out["target_reached"] = "best" in out and out["best"]["mean_return"] >= target

    def shown(levels: list[dict[str, Any]]) -> list[dict[str, Any]]:
        return [{"level": i, "step": e["step"], key: e[key], "mean_return": e["mean_return"],
                 "confirmed": e["step"] in confirmed, "outside_band": bool(e.get("outside_band"))}
                for i, e in enumerate(levels)]

    # as `paws behaviour train` selects: evaluations of at least its own episode count (up to 50) count
    min_episodes = min(int(cfg.get("eval_episodes", MIN_EVAL_EPISODES)), MIN_EVAL_EPISODES)
    min_step = int(cfg.get("learning_starts", 0))
    try:
        out["levels"] = shown(select_levels(scored, min_episodes, min_step=min_step, key=key))
    except LevelsNotFound as e:
        out["missing"] = str(e)
        try:
            out["nearest"] = shown(select_levels(scored, min_episodes, min_step=min_step, key=key, closest=True))
        except LevelsNotFound:
            pass
    return out


def ship(folder: Path, dest: Optional[Path] = None) -> Path:
    """Copy the manifest's actor files (.pt + .json) and the manifest into `dest`
    (default trainer/behaviour/checkpoints/<task>/), replacing the actor files there; no training state travels."""
    folder = Path(folder)
    manifest = json.loads((folder / MANIFEST).read_text())
    dest = Path(dest) if dest else SHIPPED_DIR / manifest["task"]
    dest.mkdir(parents=True, exist_ok=True)
    for old in [*dest.glob("actor_*.pt"), *dest.glob("actor_*.json")]:  # an earlier selection's files
        old.unlink()
    for lvl in manifest["levels"]:
        src = folder / lvl["path"]
        for f in (src, src.with_suffix(".json")):
            shutil.copy2(f, dest / f.name)
    (dest / MANIFEST).write_text(json.dumps(manifest, indent=1))
    return dest


SNAPSHOT_PER_BAND = 2  # the checkpoints a snapshot keeps for each band
SNAPSHOT_BEST_RISE = 1.15  # how far above max(best so far, target) a locomotion run's best may still rise


def snapshot_steps(index: list[dict[str, Any]], task: str, learning_starts: int,
                   confirmed: Optional[dict[int, dict[str, Any]]] = None) -> set[int]:
    """The checkpoints whose actors a snapshot of an unfinished run keeps: every confirmed one, the
    latest, the last one saved before learning (an untrained L0), the nearest levels, and for each band
    the `SNAPSHOT_PER_BAND` checkpoints a selection takes first (L0's latest, L1-L2's earliest, L3's
    best). On locomotion the bands are shares of a best return still to come, so they are taken twice:
    of the best so far, and of `SNAPSHOT_BEST_RISE` times the larger of it and the task's target."""
    confirmed = confirmed or {}
    key = score_key(task)
    counted = sorted((e for e in with_confirmations(index, confirmed) if "success_rate" in e and not e.get("dropped")),
                     key=lambda e: e["step"])
    keep = {e["step"] for e in counted if e["step"] in confirmed}
    if counted:
        keep.add(counted[-1]["step"])
    early = [e for e in counted if e["step"] <= learning_starts]
    if early:
        keep.add(early[-1]["step"])
    learned = [e for e in counted if e["step"] > learning_starts]
    if key == "return_share":
        best = max((e["mean_return"] for e in learned), default=0.0)
        scales = [best, max(best, RETURN_TARGETS.get(task, best)) * SNAPSHOT_BEST_RISE]
        variants = [[{**e, key: max(e["mean_return"], 0.0) / b if b > 0 else 0.0} for e in learned] for b in scales]
    else:
        variants = [learned]
    n = SNAPSHOT_PER_BAND
    for entries in variants:
        for b, band in enumerate(BANDS):
            inside = [e for e in entries if _in_band(e, band, key)]
            if b == 0:
                picked = inside[-n:]
            elif b == len(BANDS) - 1:
                picked = sorted(inside, key=lambda e: (e[key], e["mean_return"]), reverse=True)[:n]
            else:
                picked = inside[:n]
            keep |= {e["step"] for e in picked}
        if len(entries) >= len(BANDS):
            try:
                keep |= {e["step"] for e in nearest_levels(entries, BANDS, key)}
            except LevelsNotFound:
                pass
    return keep


def snapshot(folder: Path, dest: Path, retries: int = 20) -> dict[str, Any]:
    """Write SAC run `folder`'s resumable state without its replay buffers into `dest` (replaced): its
    config, confirmations and checkpoint index (entries whose actor is left out marked `dropped`), the
    networks, alpha and RNG states (no optimiser state) and step, and the actors of `snapshot_steps`.
    `paws behaviour train --out` on a copy of `dest` resumes it (`trainer.behaviour.sac`). The run may be
    training meanwhile: a state read while it was being saved is read again. Returns the step, the kept
    steps and the count left out."""
    import time

    import torch

    folder, dest = Path(folder), Path(dest)
    state = folder / "state"
    if not (state / "progress.json").is_file():
        raise FileNotFoundError(f"{folder} holds no saved SAC state (no state/progress.json)")
    if (dest / "state" / "buffers.npz").exists():
        raise ValueError(f"{dest} holds a run with its buffers, not a snapshot: it is not replaced")
    for _ in range(retries):
        progress = read_json(state / "progress.json")
        learner = torch.load(state / "learner.pt", map_location="cpu", weights_only=False)
        # progress.json is written last: a learner file newer than it is a save under way
        if (state / "learner.pt").stat().st_mtime <= (state / "progress.json").stat().st_mtime and \
                read_json(state / "progress.json")["step"] == progress["step"]:
            break
        time.sleep(1.0)
    else:
        raise RuntimeError(f"{folder}'s state was being saved at every read; try again")
    step = progress["step"]
    cfg = read_json(folder / "config.json")
    confirmed = load_confirmations(folder)
    index = [e for e in read_json(folder / "checkpoints.json", []) if e["step"] <= step]
    wanted = snapshot_steps(index, cfg["task"], int(cfg.get("learning_starts", 0)), confirmed)
    keep = {e["step"] for e in index if e["step"] in wanted and (folder / e["path"]).is_file()}
    tmp = dest.with_name(dest.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    (tmp / "state").mkdir(parents=True)
    sac = {k: v for k, v in learner["sac"].items() if not k.endswith("_opt")}
    torch.save({**learner, "sac": sac}, tmp / "state" / "learner.pt")
    write_json(tmp / "state" / "progress.json", progress)
    write_json(tmp / "config.json", cfg)
    write_json(tmp / "checkpoints.json", [e if e["step"] in keep else {**e, "dropped": True} for e in index])
    if confirmed:
        save_confirmations(tmp, confirmed)
    for e in index:
        if e["step"] in keep:
            src = folder / e["path"]
            for f in (src, src.with_suffix(".json")):
                shutil.copy2(f, tmp / f.name)
    old = dest.with_name(dest.name + ".old")
    shutil.rmtree(old, ignore_errors=True)
    if dest.exists():
        dest.rename(old)
    tmp.rename(dest)
    shutil.rmtree(old, ignore_errors=True)
    return {"step": step, "kept": sorted(keep), "dropped": len(index) - len(keep)}


def level_checkpoints(manifest_path: Path) -> list[str]:
    """The four actor paths of a manifest, worst first (for `paws dataset create --checkpoint`)."""
    manifest_path = Path(manifest_path)
    manifest = json.loads(manifest_path.read_text())
    return [str(manifest_path.parent / lvl["path"]) for lvl in manifest["levels"]]
