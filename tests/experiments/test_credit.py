"""`python -m experiments.credit`: Spearman's rank correlation as the paper's Eq. 26 defines it,
the binned curves of its figure, a run's advantage model rebuilt from its folder, and the whole
command on two real tiny runs (`check_credit`, called by tests/experiments/test_repro_run.py's
locomotion test on its PAWS and PAWS-state runs)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from experiments import credit

ROOT = Path(__file__).resolve().parents[2]


def test_spearman_is_eq_26_with_tied_ranks_shared():
    # by hand: ranks x (1.5, 1.5, 3, 4), y (1, 3, 2, 4); centred (-1, -1, 0.5, 1.5) and (-1.5, 0.5, -0.5, 1.5):
    # sum of products 3, squares 4.5 and 5, so r = 3 / sqrt(22.5)
    assert credit.spearman([1, 1, 2, 3], [10, 30, 20, 40]) == pytest.approx(3 / 22.5 ** 0.5)
    y = np.random.default_rng(0).normal(size=40)
    assert credit.spearman(y, 3 * y + 1) == pytest.approx(1.0)
    assert credit.spearman(y, -np.exp(y)) == pytest.approx(-1.0)  # any decreasing map
    assert np.isnan(credit.spearman(np.ones(5), y[:5]))
    rows = credit.rowwise_spearman(np.stack([y[:10], y[10:20]]), np.stack([y[:10], -y[10:20]]))
    assert rows == pytest.approx([1.0, -1.0])


def test_segment_sums_discount_each_step():
    x = np.array([[1.0, 2.0, 4.0]])
    assert credit.segment_sums(x, 1.0) == pytest.approx([7.0])
    assert credit.segment_sums(x, 0.5) == pytest.approx([1.0 + 1.0 + 1.0])


def test_the_binned_curve_rises_exactly_when_the_value_follows_the_key():
    rng = np.random.default_rng(2)
    key = rng.normal(size=1000)
    centre, mean = credit.binned_by_rank(key, 2 * key, bins=10)
    assert len(centre) == len(mean) == 10 and centre[0] < 0.1 and centre[-1] > 0.9
    assert np.all(np.diff(mean) > 0)
    _, noise = credit.binned_by_rank(key, rng.normal(size=1000), bins=10)
    assert not np.all(np.diff(noise) > 0)


def test_the_likelihood_segments_are_one_fixed_draw_a_dataset():
    a, b = credit.likelihood_segments(500, 3), credit.likelihood_segments(500, 3)
    assert np.array_equal(a, b) and len(np.unique(a)) == credit.SEGMENTS
    assert not np.array_equal(a, credit.likelihood_segments(500, 4))
    assert len(credit.likelihood_segments(30, 3)) == 30


def check_credit(tmp_path: Path, out: Path, env: dict[str, str]) -> None:
    """`experiments.credit` on a reproduction's finished PAWS and PAWS-state runs (seed 0 of
    Hopper-v5 on its shipped SAC levels; tests/experiments/test_repro_run.py makes them, so that
    the suite trains them once): every number in range, the page's block and the figure, and a
    second call that finds every run measured."""
    page = tmp_path / "results" / "page.md"
    page.parent.mkdir()
    page.write_text("# Page\n")
    cmd = [sys.executable, "-m", "experiments.credit", "--results", str(out / "results.json"), "--out", str(out),
           "--page", str(page)]
    p = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    runs = json.loads((out / "credit.json").read_text())
    assert sorted((m["algo"], m["seed"]) for m in runs) == [("paws", 0), ("paws-state", 0)]
    for m in runs:  # every run has its policy's likelihood measure, and each has an advantage model
        for key in ("likelihood_spearman", "segment_spearman", "step_spearman", "within_segment_spearman"):
            assert -1.0 <= m[key] <= 1.0, (m["algo"], key)
        assert len(m["segment_curve"][0]) == credit.BINS
    paws = next(m for m in runs if m["algo"] == "paws")
    for name in ("start", "level"):  # its own weights split, beside D's shares
        assert sum(paws[f"weight_by_{name}"]) == pytest.approx(1.0, abs=0.01)
        assert sum(paws[f"data_by_{name}"]) == pytest.approx(1.0, abs=0.01)
    assert "weight_by_start" not in next(m for m in runs if m["algo"] == "paws-state")
    text = page.read_text()
    assert "<!-- credit:begin -->" in text and "| Hopper-v5 | 1 | " in text
    assert "PAWS minus PAWS-state, paired by task and seed:" in text and (out / "credit.png").is_file()
    assert "**Where each PAWS run put its weight**" in text and "| Hopper-v5 | 0 | " in text

    # A PAWS run measured before its weights were split is measured again while its folder is there.
    (out / "credit.json").write_text(json.dumps([{k: v for k, v in m.items() if k != "weight_by_start"} for m in runs]))
    p = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    assert json.loads((out / "credit.json").read_text()) == runs

    # A second call finds every run measured: it reads no dataset (none is left to read).
    (out / "credit.json").write_text(json.dumps([{**m, "likelihood_spearman": 0.5} for m in runs]))
    p = subprocess.run([*cmd[:-2]], cwd=ROOT, env=dict(env, PAWS_DATA_DIR=str(tmp_path / "nowhere")),
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    assert "| Hopper-v5 | 1 / 1 | 0.500 | 0.500 |" in p.stdout


def test_table11_counts_each_algorithms_seeds_and_pairs_only_where_both_ran():
    keys = ("likelihood_spearman", "segment_spearman", "step_spearman", "within_segment_spearman")
    runs = [{"task": "door-open-v3", "algo": a, "seed": s, **dict.fromkeys(keys, x)}
            for a, s, x in (("paws", 0, 0.3), ("paws", 1, 0.4), ("paws-state", 0, 0.2))]
    text = credit.tables(runs)
    assert "| door-open-v3 | 1 / 2 | 0.200 | 0.350 ± 0.100 | 0.276 | 0.303 |" in text
    assert "paired by task and seed: +0.100 (1 pair)." in text
    assert "| door-open-v3 | 2 | 0.350 ± 0.100 |" in text  # Fig. 1 is PAWS's alone
    assert "Where each PAWS run put its weight" not in text  # no run has its weights split


def test_the_weight_table_gives_each_bins_share_of_the_weight_over_its_share_of_d():
    split = {"start_bins": ["0-31", "32+"], "levels": ["L0", "L1"], "data_by_level": [0.5, 0.5]}
    runs = [{"task": "Hopper-v5", "algo": "paws", "seed": 1, **split, "weight_by_start": [0.1, 0.9],
             "data_by_start": [0.2, 0.8], "weight_by_level": [0.25, 0.75]},
            {"task": "Hopper-v5", "algo": "paws", "seed": 0, **split, "weight_by_start": [0.2, 0.8],
             "data_by_start": [0.2, 0.8], "weight_by_level": [0.1, 0.9]},
            {"task": "Hopper-v5", "algo": "paws", "seed": 2},  # measured before the split
            {"task": "Hopper-v5", "algo": "paws", "seed": 3, "weight_by_start": None}]  # its folder kept no weights

    lines = credit.weight_table(runs)

    assert "| task | seed | 0-31 | 32+ | best level |" in lines
    rows = [x for x in lines if x.startswith("| Hopper-v5")]
    assert rows == ["| Hopper-v5 | 0 | 1.00 | 1.00 | 90% (50%) |", "| Hopper-v5 | 1 | 0.50 | 1.12 | 75% (50%) |"]


def test_fig1_draws_paws_runs_alone_as_its_table(tmp_path):
    curve = [[0.0, 1.0], [0.0, 1.0]]
    runs = [{"task": "Hopper-v5", "algo": a, "seed": s, "segment_curve": curve, "step_curve": curve}
            for a, s in (("paws", 0), ("paws-state", 0), ("paws", 1))]
    runs.append({"task": "Hopper-v5", "algo": "paws", "seed": 2})  # measured without an advantage model

    assert [(m["algo"], m["seed"]) for m in credit.figure_runs(runs)] == [("paws", 0), ("paws", 1)]
    assert credit.figure(runs, tmp_path / "fig.png") and (tmp_path / "fig.png").is_file()
    assert not credit.figure([runs[1]], tmp_path / "none.png")  # PAWS-state alone draws nothing


def test_the_learned_advantage_is_scored_as_the_run_scored_it(tmp_path):
    """`learned_advantage` rebuilds the run's model from its folder: the same scores as the
    model it saved, on the run's own config."""
    import torch

    from trainer.algos import paws
    from trainer.learn.config import build, to_dict
    from trainer.learn.policy import autocast

    cfg = build(paws.Config, {"mlp_hidden": 8, "mlp_layers": 2, "gamma": 0.95})
    torch.manual_seed(0)
    model = paws.build_advantage_model(cfg, 5, 2)
    (tmp_path / "checkpoints").mkdir()
    torch.save({"state_dict": model.state_dict(), "obs_dim": 5, "action_dim": 2},
               tmp_path / "checkpoints" / "advantage.pt")
    (tmp_path / "config.json").write_text(json.dumps({"algo": "paws", "config": to_dict(cfg)}))
    rng = np.random.default_rng(0)
    obs, act = rng.normal(size=(3, 6, 5)).astype(np.float32), rng.normal(size=(3, 6, 2)).astype(np.float32)
    scores, gamma = credit.learned_advantage(tmp_path, obs, act)
    model.eval()
    with torch.no_grad(), autocast(cfg.runtime, torch.device("cpu")):  # bf16 where the run's would be
        want = model(torch.as_tensor(obs), torch.as_tensor(act)).float().numpy()
    assert gamma == 0.95 and scores.shape == (3, 6) and scores == pytest.approx(want, rel=1e-5)
    with torch.no_grad():  # a run that computed in fp32 is scored in fp32 on any machine
        fp32 = model(torch.as_tensor(obs), torch.as_tensor(act)).numpy()
    assert credit.learned_advantage(tmp_path, obs, act, bf16=False)[0] == pytest.approx(fp32, rel=1e-5)


def test_a_run_whose_folder_is_gone_is_named_not_measured(tmp_path):
    """A data folder made again on another machine holds no earlier run folders: those runs are
    named, the cached ones kept, and nothing is computed for them."""
    cached = {"key": "k0", "task": "door-open-v3", "algo": "paws", "seed": 0}
    (tmp_path / "credit.json").write_text(json.dumps([cached]))
    rows = [{"key": k, "status": "succeeded", "algo": "paws", "task": "door-open-v3", "seed": s, "variant": "default",
             "dataset_id": 1, "folder": f"runs/{k}"} for k, s in (("k0", 0), ("k1", 1))]
    runs, gone = credit.measured(rows, tmp_path / "credit.json", tmp_path / "data")
    assert runs == [cached] and gone == ["door-open-v3 paws seed 1"]


def test_a_paws_run_whose_folder_keeps_no_weights_is_split_as_none(tmp_path):
    (tmp_path / "checkpoints").mkdir()  # a run folder without checkpoints/last.pt

    assert credit.weight_split(tmp_path) == {"weight_by_start": None}
