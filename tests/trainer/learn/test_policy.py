"""The shared policy on tiny in-memory data: weighted segment drawing and the Gaussian log-probability."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
import torch

from trainer.learn import policy as policy_mod
from trainer.learn.data import OfflineData
from trainer.learn.evaluation import EvalConfig
from trainer.learn.metrics import Tracker
from trainer.learn.policy import GaussianPolicy, PolicyConfig, PolicyFitter, RuntimeConfig

K, T, D_OBS, D_ACT = 4, 3, 2, 2


def tiny_data() -> OfflineData:
    """4 segments of 3 steps; segment k's observations are all k (so a batch names its segments)."""
    obs = np.repeat(np.arange(K, dtype=np.float32)[:, None, None], T, axis=1).repeat(D_OBS, axis=2)  # (K, T, D_obs)
    action = np.linspace(-0.5, 0.5, K * T * D_ACT, dtype=np.float32).reshape(K, T, D_ACT)
    empty = {"seg_1": np.zeros(0, dtype=np.int64), "seg_2": np.zeros(0, dtype=np.int64),
             "label": np.zeros(0, dtype=np.float32)}
    return OfflineData(task="door-open-v3", obs=obs, action=action, train=dict(empty), val=dict(empty), n_labels=0)


def tiny_fitter(batch_segments: int = 16) -> PolicyFitter:
    torch.manual_seed(0)
    cfg = PolicyConfig(hidden=8, depth=1, dropout=0.0, batch_segments=batch_segments)
    rt = RuntimeConfig(device="cpu", threads=1, bf16=False)
    return PolicyFitter(tiny_data(), cfg, EvalConfig(), rt, Tracker(), torch.device("cpu"), seed=0, total_steps=1)


@pytest.fixture
def drawn(monkeypatch: pytest.MonkeyPatch) -> list[np.ndarray]:
    """Every batch's segment indices, read off the observations the policy is asked about (segment
    k's observations are all k in `tiny_data`)."""
    seen: list[np.ndarray] = []
    real = GaussianPolicy.log_prob

    def spy(self, obs, action):
        if obs.dim() == 3:  # a batch (B, T, D_obs), not a test's own call
            seen.append(obs[:, 0, 0].long().numpy().copy())  # (B,)
        return real(self, obs, action)

    monkeypatch.setattr(GaussianPolicy, "log_prob", spy)
    return seen


@pytest.mark.parametrize("weights", [
    # segment weights broadcast over t: segment means 0, 0, 1, 3
    np.array([[0.0] * T, [0.0] * T, [1.0] * T, [3.0] * T]),
    # per-step weights with the same segment means (0, 0, 1, 3): drawing follows the mean
    np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.5, 1.0, 1.5], [0.0, 3.0, 6.0]]),
])
def test_segments_are_drawn_in_proportion_to_their_weight(weights, drawn):
    fitter = tiny_fitter(batch_segments=16)
    loss_fn = fitter.weighted_mle_loss(weights)
    rng = np.random.default_rng(123)
    for _ in range(500):  # 500 batches x 16 = 8000 draws
        loss, stats = loss_fn(rng)
        assert torch.isfinite(loss)
    idx = np.concatenate(drawn)
    assert len(idx) == 500 * 16
    counts = np.bincount(idx, minlength=K)
    # weight 0 -> probability 0: never drawn
    assert counts[0] == 0 and counts[1] == 0
    # p = (0, 0, 1/4, 3/4): count_3 / count_2 ~ 3 (sd ~0.08 at 8000 draws); uniform drawing over the
    # non-zero segments gives 1, drawing by squared weight 9.
    assert counts[3] / counts[2] == pytest.approx(3.0, abs=0.25)
    assert counts[3] / len(idx) == pytest.approx(0.75, abs=0.02)


def test_uniform_weights_draw_uniformly(drawn):
    fitter = tiny_fitter(batch_segments=16)
    loss_fn = fitter.weighted_mle_loss(np.ones((K, T)))  # BC: w = 1
    rng = np.random.default_rng(7)
    for _ in range(250):  # 4000 draws, 1000 expected per segment (sd ~27)
        loss_fn(rng)
    freq = np.bincount(np.concatenate(drawn), minlength=K) / 4000
    assert freq == pytest.approx([0.25] * K, abs=0.03)


def test_batch_loss_weights_steps_relative_to_their_segment_mean(drawn):
    fitter = tiny_fitter(batch_segments=5)
    # only segment 3 carries weight; its steps weigh 2, 4, 6 (mean 4) -> relative 0.5, 1, 1.5
    weights = np.zeros((K, T))
    weights[3] = [2.0, 4.0, 6.0]
    loss_fn = fitter.weighted_mle_loss(weights)
    loss, stats = loss_fn(np.random.default_rng(0))
    assert np.all(drawn[0] == 3)
    data = fitter.data
    with torch.no_grad():
        logp = fitter.policy.log_prob(torch.as_tensor(data.obs[3]), torch.as_tensor(data.action[3]))  # (T,)
    # -(mean over B x T of rel_t logp_t); B copies of segment 3 average to -(0.5 l0 + 1 l1 + 1.5 l2) / 3.
    # Raw weights (2, 4, 6) would give 4x this.
    expected = -(0.5 * logp[0] + 1.0 * logp[1] + 1.5 * logp[2]).item() / 3
    assert loss.item() == pytest.approx(expected, rel=1e-5)
    assert float(stats["train/policy_loss"]) == pytest.approx(expected, rel=1e-5)
    assert float(stats["train/log_prob"]) == pytest.approx(logp.mean().item(), rel=1e-5)


def reference_log_prob(policy: GaussianPolicy, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
    """log pi(a|s) written out plainly: each layer on the (B, T, D) batch, ReLU out of place and the
    dropout mask from `Generator.bytes` as first written."""
    x = obs
    for layer in policy.net:
        if isinstance(layer, torch.nn.Linear):
            x = torch.nn.functional.linear(x, layer.weight, layer.bias)
        elif isinstance(layer, torch.nn.ReLU):
            x = torch.relu(x)
        else:
            seed = int(torch.randint(0, 2**62, (1,)).item())
            u = np.frombuffer(np.random.Generator(np.random.PCG64(seed)).bytes(2 * x.numel()), dtype=np.uint16)
            mask = (u < layer.keep_below).astype(np.float32) * np.float32(1 / (1 - layer.p))
            x = x * torch.from_numpy(mask.reshape(x.shape))
    mean = torch.tanh(x.float())
    z = (action - mean) / torch.full_like(mean, math.log(policy.cfg.fixed_std)).exp()
    return (-0.5 * z.square()).sum(-1)


def test_update_is_bit_for_bit_a_plain_reference_update():
    """The fitter's loss, gradients and Adam step (pre-stacked tensors, flattened rows, in-place
    ReLU, the mask from raw PCG64 words, multi-tensor Adam) equal the straightforward ones exactly."""
    torch.manual_seed(0)
    data = tiny_data()
    cfg = PolicyConfig(hidden=16, depth=2, dropout=0.25, batch_segments=5)
    rt = RuntimeConfig(device="cpu", threads=1, bf16=False)
    fitter = PolicyFitter(data, cfg, EvalConfig(), rt, Tracker(), torch.device("cpu"), seed=0, total_steps=3)
    ref = copy.deepcopy(fitter.policy)
    ref_opt = torch.optim.Adam(ref.parameters(), lr=cfg.lr, foreach=False)
    weights = np.array([[1.0, 2.0, 3.0], [0.5, 0.5, 0.5], [0.0, 1.0, 0.0], [4.0, 1.0, 1.0]])
    loss_fn = fitter.weighted_mle_loss(weights)
    seg_mean = weights.mean(-1)
    rel = torch.as_tensor(weights / seg_mean[:, None], dtype=torch.float32)
    rng, ref_rng = np.random.default_rng(5), np.random.default_rng(5)
    for step in range(3):
        torch.manual_seed(100 + step)
        loss, _ = loss_fn(rng)
        fitter.opt.zero_grad()
        loss.backward()
        torch.manual_seed(100 + step)
        idx = ref_rng.choice(K, size=5, replace=True, p=seg_mean / seg_mean.sum())
        logp = reference_log_prob(ref, torch.as_tensor(data.obs[idx]), torch.as_tensor(data.action[idx]))
        ref_loss = -(rel[idx] * logp).mean()
        ref_opt.zero_grad()
        ref_loss.backward()
        assert torch.equal(loss, ref_loss)
        for p, q in zip(fitter.policy.parameters(), ref.parameters()):
            assert torch.equal(p.grad, q.grad)
        fitter.opt.step()
        ref_opt.step()
        for p, q in zip(fitter.policy.parameters(), ref.parameters()):
            assert torch.equal(p, q)


@pytest.mark.parametrize("n", [1, 3, 5, 8, 1023])
def test_pcg64_uint16_are_the_generators_bytes(n):
    want = np.frombuffer(np.random.Generator(np.random.PCG64(9)).bytes(2 * n), dtype="<u2")
    assert np.array_equal(policy_mod.pcg64_uint16(9, n), want)


@pytest.mark.parametrize("bad", [
    np.zeros((K, T)),  # all zero
    np.array([[1.0] * T, [-1.0] * T, [1.0] * T, [1.0] * T]),  # negative
    np.array([[1.0] * T, [np.nan] * T, [1.0] * T, [1.0] * T]),  # not finite
])
def test_invalid_weights_are_rejected(bad):
    with pytest.raises(ValueError, match="non-negative"):
        tiny_fitter().weighted_mle_loss(bad)


# --- the log-probability ---------------------------------------------------------------------------

def tiny_policy(fixed_std=0.5 ** 0.5) -> GaussianPolicy:
    torch.manual_seed(0)
    pol = GaussianPolicy(D_OBS, D_ACT, PolicyConfig(hidden=8, depth=2, dropout=0.25, fixed_std=fixed_std))
    return pol.eval()  # no dropout: the mean is a function of the state


def test_fixed_std_log_prob_is_minus_squared_distance_to_the_mean():
    pol = tiny_policy()
    obs = torch.tensor([[0.3, -0.2]])
    with torch.no_grad():
        mu, log_std = pol(obs)
        assert log_std[0].tolist() == pytest.approx([math.log(0.5 ** 0.5)] * D_ACT)  # sigma = 1/sqrt 2: -0.3466
        # a1 = mu + (0.1, 0.2): ||a1 - mu||^2 = 0.05; a2 = mu + (-0.3, 0): ||a2 - mu||^2 = 0.09
        a1 = mu + torch.tensor([[0.1, 0.2]])
        a2 = mu + torch.tensor([[-0.3, 0.0]])
        diff = (pol.log_prob(obs, a1) - pol.log_prob(obs, a2)).item()
    # -(0.05 - 0.09) = 0.04 (with sigma = 1 it would be 0.02, with a learned scale something else)
    assert diff == pytest.approx(0.04, abs=1e-5)


def test_fixed_std_log_prob_is_maximal_at_the_mean():
    pol = tiny_policy()
    obs = torch.tensor([[0.3, -0.2], [-1.0, 2.0]])
    with torch.no_grad():
        mu = pol(obs)[0]  # (2, D_act)
        at_mu = pol.log_prob(obs, mu)  # (2,)
        for delta in ([0.01, 0.0], [0.0, -0.01], [0.3, 0.3], [-1.0, 0.5]):
            d = torch.tensor(delta)
            other = pol.log_prob(obs, mu + d)
            assert torch.all(other < at_mu)
            # and the gap is exactly ||d||^2: e.g. 0.01^2 = 1e-4, 0.3^2 + 0.3^2 = 0.18
            assert (at_mu - other).tolist() == pytest.approx([float(d.square().sum())] * 2, abs=1e-5)


def test_mean_is_tanh_bounded_and_is_the_deterministic_action():
    pol = tiny_policy()
    obs = torch.tensor([[100.0, -100.0], [-300.0, 50.0]])  # far outside the data: raw outputs of size ~10-100
    with torch.no_grad():
        mu = pol(obs)[0]
        raw = pol.net(obs)
        assert raw.abs().max() > 1.0  # so the bound below is tanh's doing
        assert torch.all(mu.abs() <= 1.0)
        assert torch.equal(pol.act(obs), mu)


def test_log_prob_shapes_sum_over_action_dims():
    pol = tiny_policy()
    obs = torch.zeros(5, 3, D_OBS)  # (B, T, D_obs)
    act = torch.zeros(5, 3, D_ACT)
    with torch.no_grad():
        assert pol.log_prob(obs, act).shape == (5, 3)


def test_learned_std_log_prob_is_the_full_gaussian_density():
    pol = tiny_policy(fixed_std=None)
    obs = torch.tensor([[0.3, -0.2], [1.0, 0.0]])
    act = torch.tensor([[0.2, -0.4], [0.0, 0.9]])
    with torch.no_grad():
        mu, log_std = pol(obs)
        expected = torch.distributions.Normal(mu, log_std.exp()).log_prob(act).sum(-1)
        assert pol.log_prob(obs, act).tolist() == pytest.approx(expected.tolist(), abs=1e-5)


def test_fixed_std_must_be_positive():
    with pytest.raises(ValueError, match="fixed_std"):
        GaussianPolicy(D_OBS, D_ACT, PolicyConfig(hidden=4, fixed_std=0.0))


def test_dropout_zeroes_a_share_p_scales_the_rest_and_follows_torchs_seed():
    drop = policy_mod.Dropout(0.25)
    x = torch.ones(256, 512)
    torch.manual_seed(7)
    y = drop(x)
    zero = (y == 0).float().mean().item()
    assert abs(zero - 0.25) < 0.01  # 131072 units: the share's SE is 0.0012
    assert torch.allclose(y[y != 0], torch.full_like(y[y != 0], 1 / 0.75))
    torch.manual_seed(7)
    assert torch.equal(drop(x), y)  # the same torch seed, the same mask
    assert not torch.equal(drop(x), y)  # the next draw differs
    drop.eval()
    assert torch.equal(drop(x), x)


def test_dropout_mask_is_pcg64s_uint16s_below_the_keep_share_exactly():
    """The mask every run's numbers rest on, written out: a change to how it is computed must give
    the same floats (runs before and after it are compared)."""
    drop = policy_mod.Dropout(0.25)
    x = torch.randn(64, 96)
    torch.manual_seed(11)
    seed = int(torch.randint(0, 2**62, (1,)).item())
    u = np.frombuffer(np.random.Generator(np.random.PCG64(seed)).bytes(2 * x.numel()), dtype=np.uint16)
    mask = np.where(u < round(0.75 * 65536), np.float32(1 / 0.75), np.float32(0)).reshape(x.shape)
    torch.manual_seed(11)
    assert torch.equal(drop(x), x * torch.from_numpy(mask))


def test_dropout_passes_gradients_through_the_kept_units_only():
    drop = policy_mod.Dropout(0.5)
    x = torch.ones(64, 64, requires_grad=True)
    torch.manual_seed(0)
    y = drop(x)
    y.sum().backward()
    assert torch.equal(x.grad, y.detach())  # d y / d x is the mask: 0 or 1 / (1 - p)


def test_dropout_rejects_a_probability_outside_0_to_1():
    with pytest.raises(ValueError, match="dropout"):
        policy_mod.Dropout(1.0)


def test_bf16_auto_follows_the_cpus_native_support_unless_the_environment_says(monkeypatch: pytest.MonkeyPatch):
    cpu = torch.device("cpu")
    monkeypatch.delenv(policy_mod.CPU_BF16_ENV, raising=False)
    for native in (False, True):
        monkeypatch.setattr(policy_mod, "native_bf16", lambda native=native: native)
        on = policy_mod.autocast(RuntimeConfig(bf16=None), cpu)
        assert isinstance(on, torch.autocast) is native
        for env, want in (("0", False), ("1", True), ("auto", native)):
            monkeypatch.setenv(policy_mod.CPU_BF16_ENV, env)
            assert policy_mod.uses_bf16(RuntimeConfig(bf16=None), cpu) is want
            assert policy_mod.uses_bf16(RuntimeConfig(bf16=not want), cpu) is (not want)  # the option wins
        monkeypatch.delenv(policy_mod.CPU_BF16_ENV)
    assert isinstance(policy_mod.autocast(RuntimeConfig(bf16=True), cpu), torch.autocast)
    assert not isinstance(policy_mod.autocast(RuntimeConfig(bf16=False), cpu), torch.autocast)
    monkeypatch.setenv(policy_mod.CPU_BF16_ENV, "yes")
    with pytest.raises(ValueError, match="PAWS_CPU_BF16 takes auto, 0 or 1, got 'yes'"):
        policy_mod.uses_bf16(RuntimeConfig(bf16=None), cpu)
