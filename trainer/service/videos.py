"""The worker's `video` job: a finished run's policy acts in a few evaluation episodes, each filmed
with the labelling clips' off-screen renderer (`trainer.sim.render`) into the run folder
(`storage.videos`: the layout, the list, the queueing).

An episode is played as evaluation plays it: the final policy acting deterministically (its mean
action) from the reset seeds of the run's first evaluation episodes, for the run's evaluation
horizon, in the precision the run evaluated in (its summary's `runtime/bf16`); it succeeds if
`info["success"]` is true at any step, and its return is the sum of its rewards. Every step is a
frame. A PAWS run's per-segment weights are written beside them as numpy, for the dataset browser
(the server reads no torch checkpoint).
"""

from __future__ import annotations

import json
import logging
from collections.abc import Callable
from typing import Any, Optional

import numpy as np
import torch

from storage import db
from storage import runs as runstore
from storage import videos as videostore
from trainer import seeds
from trainer.learn.evaluation import EvalConfig
from trainer.learn.inspect import NoWeights, run_weights
from trainer.learn.metrics import Cancelled
from trainer.learn.policy import RuntimeConfig, autocast, load_policy
from trainer.sim.render import ClipSpec, ClipWriter, SegmentRenderer

log = logging.getLogger(__name__)

SIZE = 128  # pixels, width = height
FPS = 20.0


def write_segment_weights(folder: Any, out: Any) -> bool:
    """A PAWS run's per-segment weights (mean 1 over D) as numpy beside its videos, where the
    server reads them without torch; False for a run without PAWS weights."""
    try:
        _, weights, _ = run_weights(folder)
    except NoWeights:
        return False
    out.mkdir(parents=True, exist_ok=True)
    tmp = out / (videostore.WEIGHTS + ".part")
    with open(tmp, "wb") as f:
        np.save(f, np.asarray(weights, dtype=np.float64))
    tmp.replace(out / videostore.WEIGHTS)
    return True


def render_run_videos(run_id: int, episodes: int = videostore.DEFAULT_EPISODES, *, size: int = SIZE,
                      fps: float = FPS, progress: Optional[Callable[[int, int], None]] = None,
                      should_stop: Optional[Callable[[], bool]] = None) -> list[dict[str, Any]]:
    """Film `episodes` evaluation episodes of run `run_id`'s final policy; returns the list it
    wrote (`storage.videos`)."""
    with db.session() as s:
        run = runstore.get_run(s, run_id)
        if run.status != "succeeded":
            raise videostore.NotFinished(f"run {run_id} is {run.status}: only a succeeded run has a policy to film")
        folder, out = runstore.run_folder(run), videostore.video_folder(run)
        summary = json.loads(run.summary_json) if run.summary_json else {}
    resolved = json.loads((folder / "config.json").read_text()).get("config", {})
    horizon = int((resolved.get("eval") or {}).get("horizon", EvalConfig().horizon))
    policy = load_policy(folder)
    # as the run's evaluation acted (a run from before `runtime/bf16` was kept: as its config resolves here)
    bf16 = summary.get("runtime/bf16", (resolved.get("runtime") or {}).get("bf16"))
    precision = RuntimeConfig(bf16=None if bf16 is None else bool(bf16))
    cpu = torch.device("cpu")
    reset_seeds = [int(x) for x in seeds.rng(run.seed, seeds.EVAL_EPISODES).integers(0, 2**31 - 1, episodes)]
    renderer = SegmentRenderer(run.task, ClipSpec(size=size, fps=fps))
    env = renderer.env
    listed: list[dict[str, Any]] = []
    try:
        for episode, reset_seed in enumerate(reset_seeds):
            if should_stop is not None and should_stop():
                raise Cancelled()
            name = f"episode_{episode}.mp4"
            writer = ClipWriter(out / name, fps, "mp4", (size, size))
            total, success, frames = 0.0, False, 0
            try:
                obs = env.reset(seed=reset_seed)
                writer.write(renderer.frame())
                for _ in range(horizon):
                    with autocast(precision, cpu):
                        action = policy.act(torch.as_tensor(np.asarray(obs, np.float32)[None]))[0].float().numpy()
                    obs, reward, done, info = env.step(action)
                    total += float(reward)
                    success |= bool(info.get("success", False))
                    writer.write(renderer.frame())
                    frames += 1
                    if done:
                        break
            except BaseException:
                writer.abandon()
                raise
            writer.close()
            listed.append({"episode": episode, "success": success, "return": total, "file": name,
                           "frames": frames + 1})
            if progress is not None:
                progress(episode + 1, episodes)
    finally:
        renderer.close()
    write_segment_weights(folder, out)
    videostore.write_index(out, listed)
    log.info("run %s: %d policy videos, %d succeeded", run_id, len(listed), sum(v["success"] for v in listed))
    return listed
