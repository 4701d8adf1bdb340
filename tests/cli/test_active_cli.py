"""`paws label batch --select` and `paws run active-pipeline`: the CLI in process (the `paws`
fixture), and the pipeline at tiny sizes."""

from __future__ import annotations

import pytest

from storage import db
from storage import labels as store
from storage import runs as runstore
from storage.pairs import pair_key
from trainer.labelling.oracle import label_oracle
from trainer.labelling.teachers import TeacherConfig
from trainer.service.pipeline import active_pipeline, rounds_table

TINY_RUN = {"steps": 10, "mlp_hidden": 16, "adv_max_steps": 20, "adv_min_steps": 10, "adv_check_every": 10,
            "policy": {"hidden": 16, "batch_segments": 4},
            "eval": {"every": 10, "episodes": 1, "horizon": 20}, "runtime": {"threads": 1}}
TINY_MODEL = {"mlp_hidden": 16, "mlp_layers": 2, "adv_max_steps": 20, "adv_min_steps": 10, "adv_check_every": 10}


@pytest.fixture
def folder(dataset: int, data_dir) -> dict:
    src = label_oracle(dataset, 10, TeacherConfig("expert"), seed=1).batch_id
    return {"dir": data_dir, "dataset": dataset, "src": src}


def test_label_batch_select_bad_values(folder, paws):
    def _error(_folder: dict, *args: str) -> str:
        return paws(*args, check=False).error()

    ds, src = str(folder["dataset"]), str(folder["src"])
    base = ("label", "batch", "--dataset", ds, "--pairs", "3")
    assert "--select 'greedy': Input should be 'uniform', 'disagreement' or 'entropy'" in \
        _error(folder, *base, "--select", "greedy", "--from-labels", src)
    assert "name the batches whose labels" in _error(folder, *base, "--select", "disagreement")
    assert "--from-labels takes integers from 1" in _error(folder, *base, "--select", "entropy", "--from-labels", "x")
    assert "no batch with id 999" in _error(folder, *base, "--select", "entropy", "--from-labels", "999")
    assert "from_labels needs select" in _error(folder, *base, "--from-labels", src)
    assert "--members 1: Input should be greater than or equal to 2" in \
        _error(folder, *base, "--select", "entropy", "--from-labels", src, "--members", "1")
    assert "unknown selection scheme 'greedy'" in _error(folder, "run", "active-pipeline", "--task",
                                                         "door-open-v3", "--select", "greedy", "--dataset", ds)
    assert "Invalid value for '--rounds'" in _error(folder, "run", "active-pipeline", "--task", "door-open-v3",
                                                    "--rounds", "0")
    assert "unknown task" in _error(folder, "run", "active-pipeline", "--task", "door-close-v9")
    with db.session() as s:  # nothing was created by the refused commands
        assert [b.id for b in store.list_batches(s, folder["dataset"])] == [folder["src"]]


def test_label_batch_select_makes_a_recorded_batch(folder, paws):
    ds, src = str(folder["dataset"]), str(folder["src"])
    p = paws("label", "batch", "--dataset", ds, "--pairs", "3", "--select", "entropy", "--from-labels", src,
             "--members", "2", "--seed", "5", "--diversity", env_dir=folder["dir"])
    batch_id = int(p.stdout.strip().splitlines()[-1])
    p = paws("label", "batch", "--dataset", ds, "--pairs", "3", "--select", "uniform",
             "--from-labels", f"{src},{batch_id}", env_dir=folder["dir"])
    second = int(p.stdout.strip().splitlines()[-1])
    with db.session() as s:
        b = store.get_batch(s, batch_id)
        assert b.status == "ready" and b.scheme == "entropy" and b.n_pairs == 3
        rec = b.selection
        assert rec is not None and rec["members"] == 2 and rec["seed"] == 5 and rec["diversity"] is True
        assert rec["from_batches"] == [folder["src"]] and rec["n_labels"] == 10
        assert store.get_batch(s, second).selection["from_batches"] == [folder["src"], batch_id]
        keys = [pair_key(c.seg_1, c.seg_2) for b_id in (folder["src"], batch_id, second)
                for c in store.comparisons(s, b_id)]
    assert len(keys) == len(set(keys)) == 16


def test_active_pipeline_rounds_then_one_run_on_all_labels(folder):
    out = active_pipeline("door-open-v3", 3, 4, "disagreement", dataset_id=folder["dataset"], seed=2,
                          members=2, options=TINY_RUN, model=TINY_MODEL, echo=False)
    rounds = out["rounds"]
    assert [r["round"] for r in rounds] == [1, 2, 3] and [r["scheme"] for r in rounds] == \
        ["sparse", "disagreement", "disagreement"]
    assert [r["labels"] for r in rounds] == [4, 8, 12]
    run = out["run"]
    assert run["status"] == "succeeded", run
    assert run["config"]["data"]["batch_ids"] == [r["batch_id"] for r in rounds]
    with db.session() as s:
        metrics = {m.key: m.value for m in runstore.metrics(s, run["id"])}
        for r in rounds[1:]:
            rec = store.get_batch(s, r["batch_id"]).selection
            assert rec["from_batches"] == [x["batch_id"] for x in rounds if x["round"] < r["round"]]
    assert metrics["labels/train_pairs"] + metrics["labels/val_pairs"] == 12  # every round's labels
    table = rounds_table(rounds)
    assert "disagreement" in table and len(table.splitlines()) == 5
