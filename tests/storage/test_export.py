import csv
import shutil

import numpy as np
import pytest

from storage import db
from storage.arrays import CorruptDataError, load_npz
from storage.datasets import get_dataset, load_rollouts
from storage.export import LABEL_COLUMNS, export, import_export
from trainer.labelling.oracle import label_oracle
from trainer.labelling.teachers import TeacherConfig


def _labels_csv(path):
    with open(path / "labels.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    return [{k: r[k] for k in LABEL_COLUMNS if k != "pair"} | {"pair": int(r["pair"])} for r in rows]


def test_paws_export_import_export_identical(dataset, tmp_path, monkeypatch):
    label_oracle(dataset, 12, TeacherConfig("expert"), seed=0)
    label_oracle(dataset, 12, TeacherConfig("return", equal_threshold=50.0), seed=0)
    with db.session() as s:
        first = export(s, dataset_id=dataset, out=tmp_path / "exp1", fmt="paws")
    a = load_npz(first / "segments.npz")
    assert a["obs"].shape == (60, 64, 35) and a["qpos"].shape[:2] == (60, 64)

    monkeypatch.setenv("PAWS_DATA_DIR", str(tmp_path / "other-data"))
    with db.session() as s:
        imported = import_export(s, first)
        assert imported.n_segments == 60 and imported.source == "imported"
        second = export(s, dataset_id=imported.id, out=tmp_path / "exp2", fmt="paws")
    b = load_npz(second / "segments.npz")
    assert sorted(a) == sorted(b)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    assert _labels_csv(first) == _labels_csv(second)
    assert len(_labels_csv(first)) == 24


def test_cpl_export_shapes_and_labels(dataset, tmp_path):
    r = label_oracle(dataset, 10, TeacherConfig("expert"), seed=3)
    with db.session() as s:
        out = export(s, dataset_id=dataset, out=tmp_path / "prefs.npz", fmt="cpl", batch_id=r.batch_id)
        ds = get_dataset(s, dataset)
    z = load_npz(out)
    assert set(z) == {"obs_1", "action_1", "obs_2", "action_2", "label"}
    assert z["obs_1"].shape == (10, 64, 35) and z["action_2"].shape == (10, 64, 4)
    assert set(np.unique(z["label"])) <= {0.0, 0.5, 1.0}
    # the arrays are the dataset's own steps
    rollouts = load_rollouts(ds)
    flat = rollouts["obs"].reshape(-1, 35)
    assert any(np.array_equal(z["obs_1"][0, 0], o) for o in flat)


def test_export_refuses_existing_path_and_bad_format(dataset, tmp_path):
    label_oracle(dataset, 4, TeacherConfig("expert"), seed=0)
    taken = tmp_path / "taken"
    taken.mkdir()
    (taken / "keep.txt").write_text("mine")
    with db.session() as s:
        with pytest.raises(FileExistsError, match="already exists"):
            export(s, dataset_id=dataset, out=taken, fmt="paws")
        with pytest.raises(ValueError, match="unknown export format 'csv'"):
            export(s, dataset_id=dataset, out=tmp_path / "x", fmt="csv")
    assert (taken / "keep.txt").read_text() == "mine"


def test_import_rejects_corrupt_export(dataset, tmp_path, monkeypatch):
    label_oracle(dataset, 4, TeacherConfig("expert"), seed=0)
    with db.session() as s:
        out = export(s, dataset_id=dataset, out=tmp_path / "e", fmt="paws")
    bad = tmp_path / "bad"
    shutil.copytree(out, bad)
    (bad / "segments.npz").write_bytes(b"not a zip file")
    monkeypatch.setenv("PAWS_DATA_DIR", str(tmp_path / "d2"))
    with db.session() as s:
        with pytest.raises(CorruptDataError, match="cannot read array file"):
            import_export(s, bad)
        with pytest.raises(CorruptDataError, match="not a paws export folder"):
            import_export(s, tmp_path / "missing")
        from storage.datasets import list_datasets
        assert list_datasets(s) == []
