"""What keeping freed memory (`trainer.memory.keep_freed_memory`) does to a training step's time.

    .venv/bin/python -m bench.bench_memory [--rounds 3] [--threads 1]

Three steps at the CPU defaults on random data of the reproduction's shapes, each timed in its own
process with glibc's own settings (`PAWS_MALLOC=default`) and with freed memory kept, in turn
(default, kept, default, kept, ...), so that both see the same machine load:
- a PAWS policy step: 16 segments of 64 steps, the 2 x 512 policy with dropout, Adam;
- a PAWS advantage-model step: 64 pairs of 64-step segments, the 3 x 256 MLP, Adam;
- a SAC update: batch 256, 2 x 256 actor and twin critics, on Walker2d's sizes.
Each process prints a digest of its parameters after the timed steps, and the benchmark stops
with an error unless the digests of both settings are equal (the same bits). Figures are per second of the process's CPU
time, the steadier on a shared machine; the ratio is default / kept (above 1: kept is faster).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import statistics
import subprocess
import sys
import time

from bench.record import report

STEPS = {"policy": 200, "advantage": 40, "sac": 300}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--parts", nargs="+", choices=list(STEPS), default=list(STEPS))
    ap.add_argument("--child", choices=list(STEPS), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        print(json.dumps(measure(args.child, args.threads)), flush=True)
        return
    print(f"{args.threads} thread(s); load average {os.getloadavg()[0]:.2f} at the start", flush=True)
    for part in args.parts:
        ms: dict[str, list[float]] = {"default": [], "kept": []}
        digests: set[str] = set()
        for i in range(args.rounds):
            for setting in ms:
                r = child(part, setting, args.threads)
                ms[setting].append(r["cpu_ms"])
                digests.add(r["digest"])
                print(f"{part:<9} round {i + 1} {setting:<7} {r['cpu_ms']:.2f} ms a step (CPU), "
                      f"{r['wall_ms']:.2f} wall; parameters {r['digest']}; load {os.getloadavg()[0]:.2f}", flush=True)
        if len(digests) != 1:
            raise SystemExit(f"{part}: the parameters differ between the settings: {sorted(digests)}")
        default, kept = statistics.median(ms["default"]), statistics.median(ms["kept"])
        report(f"{part} step CPU time, glibc's settings against freed memory kept, {args.threads} thread(s)",
               default, kept, "ms", "the same step with freed memory kept",
               command=f"python -m bench.bench_memory --rounds {args.rounds} --threads {args.threads}")


def child(part: str, setting: str, threads: int) -> dict:
    env = dict(os.environ, PAWS_MALLOC="default" if setting == "default" else "keep")
    cmd = [sys.executable, "-m", "bench.bench_memory", "--child", part, "--threads", str(threads)]
    out = subprocess.run(cmd, env=env, check=True, capture_output=True, text=True).stdout
    return dict(json.loads(out.strip().splitlines()[-1]))


def measure(part: str, threads: int) -> dict:
    import numpy as np
    import torch

    from trainer.memory import ENV, keep_freed_memory

    kept = keep_freed_memory()
    if kept != (os.environ.get(ENV) != "default"):
        raise SystemExit(f"{ENV}={os.environ.get(ENV)} but malloc's settings {'were' if kept else 'were not'} changed")
    torch.set_num_threads(threads)
    torch.manual_seed(0)
    gen = torch.Generator().manual_seed(1)
    step, params = make_step(part, gen, np.random.default_rng(0))
    for _ in range(5):
        step()
    c0, t0 = time.process_time(), time.perf_counter()
    for _ in range(STEPS[part]):
        step()
    cpu, wall = time.process_time() - c0, time.perf_counter() - t0
    h = hashlib.sha256()
    for p in params:
        h.update(p.detach().numpy().tobytes())
    return {"cpu_ms": cpu / STEPS[part] * 1e3, "wall_ms": wall / STEPS[part] * 1e3, "digest": h.hexdigest()[:16]}


def make_step(part: str, gen, rng):  # type: ignore[no-untyped-def]
    """The step to time and the parameters it trains."""
    import torch

    if part == "policy":
        from trainer.learn.policy import GaussianPolicy, PolicyConfig

        policy = GaussianPolicy(39, 4, PolicyConfig())
        opt = torch.optim.Adam(policy.parameters(), lr=3e-4, foreach=True)
        obs, act = torch.randn(2000, 64, 39, generator=gen), torch.rand(2000, 64, 4, generator=gen) * 2 - 1
        rel = torch.rand(2000, 64, generator=gen)

        def policy_step() -> None:
            idx = torch.as_tensor(rng.choice(2000, size=16))
            loss = -(rel[idx] * policy.log_prob(obs[idx], act[idx])).mean()
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
        return policy_step, list(policy.parameters())
    if part == "advantage":
        from trainer.algos.paws import MLPAdvantage

        model = MLPAdvantage(39, 4, 256, 3)
        opt = torch.optim.Adam(model.parameters(), lr=3e-4)
        o1, o2 = torch.randn(64, 64, 39, generator=gen), torch.randn(64, 64, 39, generator=gen)
        a1, a2 = torch.rand(64, 64, 4, generator=gen), torch.rand(64, 64, 4, generator=gen)
        label = torch.randint(0, 2, (64,), generator=gen).float()

        def advantage_step() -> None:
            logits = model(o1, a1).sum(-1) - model(o2, a2).sum(-1)
            loss = torch.nn.functional.binary_cross_entropy_with_logits(logits, label)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
        return advantage_step, list(model.parameters())
    from trainer.behaviour.sac import SAC, SACConfig

    sac = SAC(SACConfig(task="Walker2d-v5"), 17, 6)
    batch = (torch.randn(256, 17, generator=gen), torch.rand(256, 6, generator=gen) * 2 - 1,
             torch.randn(256, generator=gen), torch.randn(256, 17, generator=gen))
    return (lambda: sac.update(*batch)), [*sac.actor.parameters(), *sac.critic.parameters()]


if __name__ == "__main__":
    main()
