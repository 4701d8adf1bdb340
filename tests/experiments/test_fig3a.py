"""`python -m experiments.fig3a`: one reproduction a segment length with the same states at every
length, and its table, end to end at a tiny size."""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from experiments import fig3a

ROOT = Path(__file__).resolve().parents[2]


def args(**kw) -> argparse.Namespace:
    base = dict(task="door-open-v3", seeds=[0, 1, 2], states=64000, pairs=10000, episodes_per_level=250,
                behaviour="checkpoints", option="{}", workers=2, out=Path("out"))
    return argparse.Namespace(**{**base, **kw})


def value(cmd: list[str], flag: str) -> str:
    return cmd[cmd.index(flag) + 1]


def test_every_length_has_the_same_states_and_states_a_policy_step():
    for length, segments, pairs, batch in ((64, 1000, 10000, 16), (32, 2000, 20000, 32), (8, 8000, 80000, 128)):
        cmd = fig3a.length_args(args(option='{"steps": 5}'), length)
        assert (value(cmd, "--segments"), value(cmd, "--pairs"), value(cmd, "--segment-len")) == (
            str(segments), str(pairs), str(length))
        assert json.loads(value(cmd, "--option")) == {"policy": {"batch_segments": batch}, "steps": 5}
        assert value(cmd, "--scheme") == "uniform" and value(cmd, "--out") == f"out/L{length}"
        assert cmd[cmd.index("--algos") + 1:cmd.index("--seeds")] == ["paws", "paws-state"]
    with pytest.raises(ValueError, match="--lengths 24"):
        fig3a.length_args(args(), 24)


def test_a_bad_length_is_refused_before_anything_runs(tmp_path):
    p = subprocess.run([sys.executable, "-m", "experiments.fig3a", "--lengths", "128", "--out", str(tmp_path / "o")],
                       cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and "--lengths 128: a segment length in 1-64" in p.stderr
    assert not (tmp_path / "o").exists()


TINY = {"steps": 10, "policy": {"hidden": 16}, "eval": {"every": 10, "episodes": 1, "horizon": 20},
        "runtime": {"threads": 1}, "adv_max_steps": 150}


@pytest.mark.slow  # two datasets and four training runs in subprocesses
def test_fig3a_runs_each_length_and_reports_them(tmp_path):
    env = dict(os.environ, PAWS_DATA_DIR=str(tmp_path / "data"), OMP_NUM_THREADS="1")
    out, page = tmp_path / "out", tmp_path / "results" / "page.md"
    cmd = [sys.executable, "-m", "experiments.fig3a", "--behaviour", "scripted", "--lengths", "16", "8",
           "--states", "640", "--pairs", "10", "--episodes-per-level", "2", "--seeds", "0", "--workers", "1",
           "--option", json.dumps(TINY), "--out", str(out)]
    p = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=900)
    assert p.returncode == 0, p.stderr[-3000:]
    for length, segments, pairs in ((16, 40, 40), (8, 80, 80)):
        plan = json.loads((out / f"L{length}" / "plan.json").read_text())
        assert plan["settings"]["segment_len"] == length and plan["settings"]["scheme"] == "uniform"
        assert plan["settings"]["segments"] == segments
        rows = json.loads((out / f"L{length}" / "results.json").read_text())
        assert sorted((r["algo"], r["pairs"], r["status"]) for r in rows) == [
            ("paws", pairs, "succeeded"), ("paws-state", pairs, "succeeded")]
    page.parent.mkdir()
    page.write_text("# Page\n")
    p = subprocess.run([*cmd, "--report-only", "--page", str(page)], cwd=ROOT, env=env, capture_output=True,
                       text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-3000:]
    text = page.read_text()
    assert "<!-- fig3a:begin -->\ndoor-open-v3, 640 states at every length" in text
    assert "| 16 | 40 | 40 | " in text and "| 8 | 80 | 80 | " in text and text.index("| 16 |") < text.index("| 8 |")
    assert (out / "fig3a.png").is_file()
