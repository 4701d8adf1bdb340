"""A `paws` export says where it came from and what it holds: the source dataset's content digest
and code revision, the code version that wrote it, digests of its own segments and labels that an
import checks; its env spec survives an import (the horizon stays the source's); and it names no
path of the machine that made it."""

from __future__ import annotations

import csv
import hashlib
import json
import re
import shutil

import pytest

from storage import db
from storage.arrays import CorruptDataError, load_npz, save_npz
from storage.datasets import content_digest, dataset_folder, get_dataset, list_datasets, load_metadata
from storage.export import LABEL_COLUMNS, export, import_digests, import_export, load_export

pytestmark = pytest.mark.backends


@pytest.mark.sim
def test_export_import_export_keeps_the_horizon_and_checks_the_digests(dataset, tmp_path, move_to):
    from trainer.labelling.oracle import label_oracle
    from trainer.labelling.teachers import TeacherConfig

    label_oracle(dataset, 8, TeacherConfig("expert"), seed=0)
    with db.session() as s:
        src = get_dataset(s, dataset)
        horizon, digest = load_metadata(src)["env_spec"]["horizon"], content_digest(src)
        git = load_metadata(src).get("git_revision")
        first = export(s, dataset_id=dataset, out=tmp_path / "e1", fmt="paws", code_version="paws-studio 9.9")
    meta = json.loads((first / "metadata.json").read_text())
    assert horizon != 64 and meta["env_spec"]["horizon"] == horizon
    assert meta["source_dataset"]["content_digest"] == digest and meta["source_dataset"]["git_revision"] == git
    assert meta["code_version"] == "paws-studio 9.9"
    assert set(meta["digests"]) == {"segments", "labels"} and all(re.fullmatch("[0-9a-f]{64}", v)
                                                                  for v in meta["digests"].values())
    assert load_export(first).metadata["digests"] == meta["digests"]

    move_to(tmp_path / "other")
    with db.session() as s:
        imported = import_export(s, first)
        assert imported.horizon == horizon
        line = import_digests(imported)
        assert f"content digest {content_digest(imported)} (this dataset)" in line
        assert f"source dataset's {digest}" in line and "matched its digests" in line
        came = load_metadata(imported)["imported_from"]
        assert came["digests"] == meta["digests"] and came["digests_checked"] is True
        second = export(s, dataset_id=imported.id, out=tmp_path / "e2", fmt="paws")
    again = json.loads((second / "metadata.json").read_text())
    assert again["env_spec"]["horizon"] == horizon
    assert f"from episodes of {horizon} steps" in (second / "README.md").read_text()
    assert again["digests"] == meta["digests"]  # the same segments and labels, the same digests


def _copy_labelled(dataset, tmp_path):
    from trainer.labelling.oracle import label_oracle
    from trainer.labelling.teachers import TeacherConfig

    label_oracle(dataset, 6, TeacherConfig("expert"), seed=0)
    with db.session() as s:
        out = export(s, dataset_id=dataset, out=tmp_path / "e", fmt="paws")
    bad = tmp_path / "bad"
    shutil.copytree(out, bad)
    return bad


@pytest.mark.sim
def test_a_changed_label_or_segment_fails_the_digest_and_registers_nothing(dataset, tmp_path, move_to):
    bad = _copy_labelled(dataset, tmp_path)
    with open(bad / "labels.csv", newline="") as f:
        rows = list(csv.reader(f))
    col = LABEL_COLUMNS.index("choice")
    flip = {"left": "right", "right": "left"}
    i = next(i for i, r in enumerate(rows[1:], 1) if r[col] in flip)
    rows[i][col] = flip[rows[i][col]]
    rows[i][LABEL_COLUMNS.index("label")] = {"left": "0.0", "right": "1.0"}[rows[i][col]]
    with open(bad / "labels.csv", "w", newline="") as f:
        csv.writer(f).writerows(rows)  # a valid table, but not the one that was exported
    move_to(tmp_path / "d2")
    with db.session() as s:
        with pytest.raises(CorruptDataError, match=r"labels.csv: content digest .* differs"):
            import_export(s, bad)
        assert list_datasets(s) == []
    with pytest.raises(CorruptDataError, match="differs"):
        load_export(bad)

    shutil.rmtree(bad)
    bad = tmp_path / "bad2"
    shutil.copytree(tmp_path / "e", bad)
    segs = load_npz(bad / "segments.npz")
    segs["reward"] = segs["reward"] + 1.0
    save_npz(bad / "segments.npz", segs)
    with db.session() as s:
        with pytest.raises(CorruptDataError, match=r"segments.npz: content digest .* differs"):
            import_export(s, bad)
        assert list_datasets(s) == []


@pytest.mark.sim
def test_an_export_without_digests_imports_and_says_it_was_not_checked(dataset, tmp_path, move_to):
    old = _copy_labelled(dataset, tmp_path)
    meta = json.loads((old / "metadata.json").read_text())
    del meta["digests"], meta["source_dataset"]["content_digest"]
    (old / "metadata.json").write_text(json.dumps(meta))
    move_to(tmp_path / "d3")
    with db.session() as s:
        ds = import_export(s, old)
        assert "was not checked" in import_digests(ds) and "not recorded" in import_digests(ds)


@pytest.mark.sim
def test_an_export_names_no_path_of_the_machine_that_made_it(dataset, tmp_path):
    from trainer.labelling.oracle import label_oracle
    from trainer.labelling.teachers import TeacherConfig

    label_oracle(dataset, 4, TeacherConfig("expert"), seed=0)
    elsewhere = tmp_path / "ckpts" / "actor_1.pt"
    elsewhere.parent.mkdir()
    elsewhere.write_bytes(b"weights")
    with db.session() as s:
        folder = dataset_folder(get_dataset(s, dataset))
    inside = folder / "levels" / "actor_2.pt"
    inside.parent.mkdir(exist_ok=True)
    inside.write_bytes(b"more weights")
    meta = json.loads((folder / "metadata.json").read_text())
    meta["levels"][0]["checkpoint_source"] = str(elsewhere)
    meta["levels"][1]["checkpoint_source"] = str(inside)
    meta["levels"][2]["checkpoint_source"] = str(tmp_path / "gone" / "actor_3.pt")
    meta["levels"][3]["behaviour"] = dict(meta["levels"][3]["behaviour"], checkpoint=str(inside))
    (folder / "metadata.json").write_text(json.dumps(meta))
    with db.session() as s:
        out = export(s, dataset_id=dataset, out=tmp_path / "e", fmt="paws")
    levels = json.loads((out / "metadata.json").read_text())["levels"]
    assert levels[0]["checkpoint_source"] == f"sha256:{hashlib.sha256(b'weights').hexdigest()}"
    assert levels[1]["checkpoint_source"] == "levels/actor_2.pt"
    assert levels[2]["checkpoint_source"] == "actor_3.pt"
    assert levels[3]["behaviour"]["checkpoint"] == "levels/actor_2.pt"
    assert str(tmp_path) not in (out / "metadata.json").read_text()
    assert str(tmp_path) not in (out / "README.md").read_text()
