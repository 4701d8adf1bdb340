"""`paws compare`, the real command line as a subprocess: a comparison of two algorithms over two
seeds on oracle labels, trained by the command's own worker (`--work`), its table as the store
gives it; `--no-wait` and `--show`; bad input is one error line and stores nothing."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from trainer.labelling.oracle import label_oracle
from trainer.labelling.teachers import TeacherConfig

PAWS = [sys.executable, "-m", "cli"]
TINY = ["--steps", "10", "--option", "policy.hidden=16", "--option", "policy.batch_segments=2",
        "--option", "eval.every=5", "--option", "eval.episodes=1", "--option", "eval.horizon=5",
        "--option", "runtime.threads=1", "--algo-option", "paws:mlp_hidden=16",
        "--algo-option", "paws:adv_max_steps=20", "--algo-option", "paws:adv_min_steps=20"]


def paws(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    p = subprocess.run(PAWS + list(args), capture_output=True, text=True, env=dict(os.environ), timeout=600)
    if check and p.returncode != 0:
        raise AssertionError(f"paws {args} failed ({p.returncode}): {p.stderr[-2000:]}")
    return p


@pytest.mark.slow
def test_compare_trains_every_run_and_prints_the_table(dataset):
    from storage import comparisons as cmp
    from storage import db

    batch = label_oracle(dataset, 20, TeacherConfig("expert"), seed=0).batch_id
    p = paws("compare", "--dataset", str(dataset), "--batch", str(batch), "--algos", "paws,bc", "--seeds", "2",
             *TINY, "--work", "--poll", "0.1")
    cid = int(p.stdout.strip().splitlines()[-1])
    with db.session() as s:
        d = cmp.describe(s, cmp.get_comparison(s, cid))
    assert d["status"] == "done" and d["runs"]["done"] == 4 and d["algos"] == ["paws", "bc"]
    assert f"comparison {cid} on dataset {dataset} (door-open-v3): done" in p.stdout
    paws_row = next(line for line in p.stdout.splitlines() if line.startswith("paws "))
    t = d["table"][0]
    assert paws_row.split()[1] == "2" and f"{100 * t['success_mean']:.1f}" in paws_row
    assert f"{t['return_mean']:.1f}" in paws_row
    assert any(line.startswith("bc ") and line.rstrip().endswith("/2") for line in p.stdout.splitlines())
    from storage import runs as runstore
    from storage.videos import list_videos

    with db.session() as s:  # --work ran the video jobs too: each run's policy filmed
        assert [len(list_videos(runstore.get_run(s, r["id"]))) for r in d["run_list"]] == [2] * 4
    shown = paws("compare", "--show", str(cid), "--json")
    assert json.loads(shown.stdout[:shown.stdout.rindex("}") + 1])["table"] == d["table"]


def test_no_wait_queues_and_bad_input_stores_nothing(dataset):
    from storage import comparisons as cmp
    from storage import db
    from storage import runs as runstore

    batch = label_oracle(dataset, 6, TeacherConfig("expert"), seed=0).batch_id
    ds = str(dataset)
    for args, message in [
        (("--dataset", ds, "--batch", "999"), "error: no batch with id 999"),
        (("--dataset", ds, "--algos", "paws,nope"), "error: unknown algorithm 'nope'"),
        (("--dataset", ds, "--algos", "bc", "--option", "adv_max_steps=3"), "error: bc: unknown option"),
        (("--dataset", ds, "--algo-option", "bc"), "error: --algo-option takes ALGO:KEY=VALUE"),
        (("--dataset", ds, "--seeds", "0"), "error: Invalid value for '--seeds'"),
        (("--batch", str(batch)), "error: --dataset is needed"),
        (("--show", "999"), "error: no comparison with id 999"),
    ]:
        p = paws("compare", *args, check=False)
        assert p.returncode == 2, (args, p.stderr)
        assert message in p.stderr and "Traceback" not in p.stderr, (args, p.stderr)
    with db.session() as s:
        assert runstore.list_runs(s) == [] and cmp.list_comparisons(s) == []
    p = paws("compare", "--dataset", ds, "--batch", str(batch), "--algos", "bc", "--algos", "cpl", "--seeds", "3",
             "--steps", "5", "--no-wait")
    cid = int(p.stdout.strip().splitlines()[-1])
    assert f"comparison {cid} on dataset {dataset} (door-open-v3): queued; runs done 0, running 0, queued 6" in p.stdout
    with db.session() as s:
        d = cmp.describe(s, cmp.get_comparison(s, cid))
        assert d["status"] == "queued" and [r["algo"] for r in d["run_list"]] == ["bc"] * 3 + ["cpl"] * 3
