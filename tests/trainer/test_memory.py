"""Keeping freed memory (`trainer.memory`): set by a run's `setup`, and the numbers stay the same."""

import json
import os
import subprocess
import sys

import pytest

# A run's set-up, then PAWS's two networks trained a few steps: their parameters' digest, and
# whether malloc's settings were changed.
SCRIPT = """
import hashlib, json
import numpy as np, torch
from trainer import memory
from trainer.algos.paws import MLPAdvantage
from trainer.learn.policy import GaussianPolicy, PolicyConfig, RuntimeConfig, setup
setup(RuntimeConfig(device="cpu", threads=1), seed=3)
policy, adv = GaussianPolicy(39, 4, PolicyConfig()), MLPAdvantage(39, 4, 256, 3)
params = [*policy.parameters(), *adv.parameters()]
opt = torch.optim.Adam(params, lr=3e-4, foreach=True)
obs, act = torch.randn(16, 64, 39), torch.rand(16, 64, 4) * 2 - 1
for _ in range(12):
    loss = -policy.log_prob(obs, act).mean() + adv(obs, act).square().mean()
    opt.zero_grad(set_to_none=True)
    loss.backward()
    opt.step()
digest = hashlib.sha256(b"".join(p.detach().numpy().tobytes() for p in params)).hexdigest()
print(json.dumps({"kept": memory.keep_freed_memory(), "digest": digest}))  # as setup() left it
"""


def run(setting: str) -> dict:
    env = dict(os.environ, PAWS_MALLOC=setting)
    out = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True, text=True, check=True,
                         timeout=300).stdout
    return json.loads(out.strip().splitlines()[-1])


@pytest.mark.slow
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt")
def test_a_run_keeps_freed_memory_and_trains_the_same_bits_as_without():
    default, kept = run("default"), run("keep")
    assert default["kept"] is False and kept["kept"] is True
    assert kept["digest"] == default["digest"]
