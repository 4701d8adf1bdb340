"""Training throughput per algorithm: gradient steps/s and samples/s (state-action pairs/s).

    .venv/bin/python -m bench.bench_train_throughput --dataset ID [--steps 200] [--threads 2]

Policy updates are timed by the shared fitter (`perf/steps_per_s`, `perf/samples_per_s`, training
time only, evaluation excluded); PAWS advantage models and the P-IQL reward model are timed on
their own for a fixed number of steps (early stopping off). Uses the dataset's labels; with
--dataset omitted a small door-open dataset with 100 oracle pairs is made first.
"""

from __future__ import annotations

import argparse
import time
from typing import Optional

from torch import nn

from bench.record import report


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dataset", type=int)
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--model-steps", type=int, default=50)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--device", default="auto")
    ap.add_argument("--preset", default="cpu", choices=["cpu", "paper"])
    ap.add_argument("--algos", nargs="+",
                    default=["paws", "paws-transformer", "paws-state", "bc", "cpl", "piql"])
    args = ap.parse_args()

    import torch

    from trainer.algos import algo_module, paws, piql
    from trainer.labelling.oracle import label_oracle
    from trainer.labelling.teachers import TeacherConfig
    from trainer.learn import data as offline
    from trainer.learn.config import build, merge
    from trainer.learn.metrics import Tracker
    from trainer.learn.policy import setup

    dataset = args.dataset
    if dataset is None:
        from trainer.behaviour.datasets import create_dataset

        dataset = create_dataset("door-open-v3", 5, 400, seed=0).id
        label_oracle(dataset, 100, TeacherConfig("expert"), seed=0)
    common = {"data": {"dataset_id": dataset}, "steps": args.steps,
              "runtime": {"threads": args.threads, "device": args.device},
              "eval": {"every": args.steps, "episodes": 1, "horizon": 1}}
    print(f"torch {torch.__version__}, {args.threads} threads, device {args.device}, "
          f"preset {args.preset}")
    peak = matmul_peak(args.threads)
    print(f"matmul peak, float32, {args.threads} threads: {peak / 1e9:.1f} GFLOP/s (1024x512 @ 512x512)")
    print(f"{'algorithm':<18} {'part':<16} {'steps/s':>9} {'samples/s':>11} {'GFLOP/s':>8} {'of peak':>8}")

    def line(name: str, part: str, steps_s: float, samples_s: float, model: Optional[nn.Module]) -> None:
        flops = samples_s * train_flops_per_sample(model) if model is not None else float("nan")
        print(f"{name:<18} {part:<16} {steps_s:9.1f} {samples_s:11.0f} {flops / 1e9:8.1f} {flops / peak:8.0%}",
              flush=True)
        if model is not None and name == "paws" and part == "policy":
            report(f"PAWS policy update FLOP/s, {args.threads} threads, against the matmul peak",
                   flops, peak, "FLOP/s", f"float32 matmul, {args.threads} threads",
                   command=f"bench_train_throughput.py --steps {args.steps} --threads {args.threads}")
    for name in args.algos:
        mod, fixed = algo_module(name)
        opts = merge(merge(mod.PRESETS[args.preset], fixed), common)
        if name == "cpl":
            opts["bc_steps"] = 0
        cfg = build(mod.Config, opts)
        device = setup(cfg.runtime, cfg.seed)
        data = offline.load(cfg.data, cfg.seed)
        t = data.obs.shape[1]
        if mod is paws:
            mcfg = build(paws.Config, merge(opts, {"adv_max_steps": args.model_steps,
                                                   "adv_min_steps": args.model_steps,
                                                   "adv_check_every": args.model_steps}))
            t0 = time.perf_counter()
            model, _ = paws.train_advantage(mcfg, data, Tracker(), device)
            sps = args.model_steps / (time.perf_counter() - t0)
            line(name, "advantage model", sps, sps * mcfg.adv_batch * 2 * t,
                 model if mcfg.advantage_model == "mlp" else None)
        if mod is piql:
            mcfg = build(piql.Config, merge(opts, {"reward_steps": args.model_steps,
                                                   "reward_check_every": args.model_steps}))
            t0 = time.perf_counter()
            piql.train_reward(mcfg, data, Tracker(), device)
            sps = args.model_steps / (time.perf_counter() - t0)
            line(name, "reward model", sps, sps * mcfg.reward_batch * 2 * t, None)
        tracker = Tracker()
        result = mod.train(build(mod.Config, merge(opts, {"adv_max_steps": args.model_steps,
                                                  "adv_min_steps": args.model_steps}
                                          if mod is paws else
                                          {"reward_steps": args.model_steps,
                                           "critic_steps": args.model_steps} if mod is piql else {})),
                  tracker)
        steps_s = tracker.curve("perf/steps_per_s")[-1]
        samples_s = tracker.curve("perf/samples_per_s")[-1]
        line(name, "policy", steps_s, samples_s, result.policy)


def matmul_peak(threads: int, seconds: float = 1.0) -> float:
    """FLOP/s of a float32 matmul of the policy's hidden-layer shape on `threads` threads."""
    matmul = Matmul(threads)
    matmul.time(seconds)
    return matmul.flops / matmul.wall


class Matmul:
    """A float32 matmul of the policy's hidden-layer shape (1024x512 @ 512x512) on `threads`
    threads; `time` may be called in turns with other work, and its FLOPs, wall and CPU seconds add up."""

    def __init__(self, threads: int):
        import torch

        torch.set_num_threads(threads)
        self.a, self.b = torch.randn(1024, 512), torch.randn(512, 512)
        for _ in range(3):
            self.a @ self.b
        self.flops, self.wall, self.cpu = 0.0, 0.0, 0.0

    def time(self, seconds: float) -> None:
        n, t0, c0 = 0, time.perf_counter(), time.process_time()
        while time.perf_counter() - t0 < seconds:
            self.a @ self.b
            n += 1
        self.flops += n * 2 * 1024 * 512 * 512
        self.wall += time.perf_counter() - t0
        self.cpu += time.process_time() - c0


def train_flops_per_sample(model: nn.Module) -> float:
    """A training step's FLOPs per sample for a stack of linear layers: 2 per weight forward and
    4 backward (the gradients of the weight and of the input), 6 x the multiply-adds."""
    return 6.0 * sum(m.in_features * m.out_features for m in model.modules() if isinstance(m, nn.Linear))


if __name__ == "__main__":
    main()
