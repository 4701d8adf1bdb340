"""`python -m experiments.repro` end to end at a tiny size: it runs its matrix in spawned worker
processes, a second start finds the finished run, and the report writes the page's block."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.experiments.test_credit import check_credit

ROOT = Path(__file__).resolve().parents[2]
TINY = {"steps": 10, "policy": {"hidden": 16, "batch_segments": 4}, "eval": {"every": 10, "episodes": 1, "horizon": 20},
        "runtime": {"threads": 1}}
ARGS = ["--tasks", "door-open-v3", "--algos", "bc", "--seeds", "0", "--few-label-algos", "--teachers",
        "--ablation-task", "", "--no-stop-on-train", "--behaviour", "scripted", "--episodes-per-level", "2",
        "--segments", "40", "--pairs", "10", "--few-pairs", "5", "--workers", "1"]


def repro(tmp_path: Path, *extra: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, PAWS_DATA_DIR=str(tmp_path / "data"), OMP_NUM_THREADS="1")
    p = subprocess.run([sys.executable, "-m", "experiments.repro", *ARGS, "--out", str(tmp_path / "out"), *extra],
                       cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    return p


@pytest.mark.slow  # a dataset and a training run in a subprocess
def test_the_reproduction_runs_resumes_and_reports(tmp_path):
    repro(tmp_path, "--option", json.dumps(TINY))
    rows = json.loads((tmp_path / "out" / "results.json").read_text())
    assert [(r["key"], r["status"]) for r in rows] == [("door-open-v3/bc/n10/s0/default", "succeeded")]
    assert (tmp_path / "out" / "success_vs_preferences.png").is_file()

    again = repro(tmp_path, "--option", json.dumps(TINY))
    assert "1 runs: 1 finished before, 0 to go" in again.stdout
    assert json.loads((tmp_path / "out" / "results.json").read_text()) == rows

    page = tmp_path / "reproduction.md"
    page.write_text("# Reproduction\n")
    repro(tmp_path, "--report-only", "--page", str(page))
    text = page.read_text()
    assert text.startswith("# Reproduction\n\n<!-- repro-results:begin -->\n1 of the 1 runs have finished")
    assert "| door-open-v3 | 0 |\n| mean of the tasks | 0 |\n<!-- repro-results:end -->\n" in text
    assert text.endswith(" (1) |\n<!-- repro-returns:end -->\n")  # Table 5 (returns), after it
    assert (tmp_path / "out" / "results.md").read_text().startswith(
        "Command: `python -m experiments.repro --tasks door-open-v3 --algos bc")

    # Another view of the same plan and runs: its own block and table; the default view's stay.
    before = (tmp_path / "out" / "results.md").read_text()
    repro(tmp_path, "--report-only", "--algos", "bc", "cpl", "--view", "methods", "--page", str(page))
    text = page.read_text()
    assert "<!-- repro-results:begin -->\n1 of the 1 runs" in text
    assert "<!-- methods-results:begin -->\n1 of the 2 runs have finished (`" in text
    assert (tmp_path / "out" / "results.md").read_text() == before
    assert "--view methods" in (tmp_path / "out" / "results-methods.md").read_text()


def test_a_second_start_on_the_same_out_is_refused_while_the_first_runs(tmp_path):
    """Two starts would each rewrite results.json from their own rows: the second is refused."""
    import fcntl

    out = tmp_path / "out"
    out.mkdir()
    with open(out / ".lock", "w") as held:
        fcntl.flock(held, fcntl.LOCK_EX | fcntl.LOCK_NB)
        env = dict(os.environ, PAWS_DATA_DIR=str(tmp_path / "data"))
        p = subprocess.run([sys.executable, "-m", "experiments.repro", *ARGS, "--out", str(out)], cwd=ROOT, env=env,
                           capture_output=True, text=True, timeout=300)
    assert p.returncode == 2 and "is in use by another start of this command" in p.stderr, p.stderr
    assert not (out / "plan.json").exists()
    p = subprocess.run([sys.executable, "-m", "experiments.repro", *ARGS, "--out", str(out), "--view", "Bad_View"],
                       cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert p.returncode == 2 and "--view 'Bad_View'" in p.stderr


HOPPER = ["--package-defaults", "--tasks", "Hopper-v5", "--algos", "paws", "paws-state", "bc", "--seeds", "0",
          "--teachers", "--few-label-algos", "--ablation-task", "", "--episodes-per-level", "2", "--segments", "100",
          "--pairs", "50", "--workers", "1", "--algo-option", 'paws={"target_neff": 0.3, "adv_max_steps": 200}',
          "--algo-option", 'paws-state={"target_neff": 0.3, "adv_max_steps": 200}']


@pytest.mark.slow  # a locomotion dataset from the shipped SAC levels and three training runs in a subprocess
@pytest.mark.skipif(not (ROOT / "trainer/behaviour/checkpoints/Hopper-v5/manifest.json").is_file(),
                    reason="Hopper-v5's behaviour levels are not shipped yet")
def test_table2_runs_on_locomotion_and_reports_returns(tmp_path):
    env = dict(os.environ, PAWS_DATA_DIR=str(tmp_path / "data"), OMP_NUM_THREADS="1")
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "experiments.repro", *HOPPER, "--out", str(out), "--option", json.dumps(TINY)]
    p = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    rows = json.loads((out / "results.json").read_text())
    assert sorted((r["key"], r["status"]) for r in rows) == [("Hopper-v5/bc/n50/s0/default", "succeeded"),
                                                             ("Hopper-v5/paws-state/n50/s0/default", "succeeded"),
                                                             ("Hopper-v5/paws/n50/s0/default", "succeeded")]
    plan = json.loads((out / "plan.json").read_text())
    assert plan["settings"]["algo_options"] == {"paws": {"target_neff": 0.3, "adv_max_steps": 200},
                                                "paws-state": {"target_neff": 0.3, "adv_max_steps": 200}}
    page = tmp_path / "locomotion.md"
    page.write_text("# Table 2\n")
    p = subprocess.run([*cmd, "--report-only", "--page", str(page)], cwd=ROOT, env=env, capture_output=True,
                       text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    text = page.read_text()
    assert "| task | seeds | PAWS-MLP | PAWS-state | BC |" in text and "| Hopper-v5 | 0 | " in text
    assert "| Hopper-v5 | BC | " in text and "repro-returns" not in text and "success" not in text
    assert (out / "return_vs_preferences.png").is_file() and not (out / "success_vs_preferences.png").exists()
    check_credit(tmp_path, out, env)  # the same runs measured against their expert (tests/experiments/test_credit.py)
