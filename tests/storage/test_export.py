import csv
import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from storage import db
from storage import labels as store
from storage.arrays import CorruptDataError, load_npz, save_npz
from storage.datasets import ROLLOUT_STEP_KEYS, get_dataset, segment_arrays
from storage.export import LABEL_COLUMNS, export, import_export, load_export
from storage.export_format import load_cpl

pytestmark = pytest.mark.backends  # each test runs on SQLite and on PostgreSQL
# The tests that label import the trainer's oracle inside (its expert runs MetaWorld, its teachers
# import torch) and are marked `sim`; the rest run without the simulator (PAWS_TEST_NO_SIM=1).


def _labels_csv(path):
    with open(path / "labels.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    return [{k: r[k] for k in LABEL_COLUMNS if k != "pair"} | {"pair": int(r["pair"])} for r in rows]


@pytest.mark.sim
def test_paws_export_import_export_identical(dataset, tmp_path, monkeypatch, move_to):
    from trainer.labelling.oracle import label_oracle
    from trainer.labelling.teachers import TeacherConfig

    label_oracle(dataset, 12, TeacherConfig("expert"), seed=0)
    label_oracle(dataset, 12, TeacherConfig("return", equal_threshold=50.0), seed=0)
    with db.session() as s:
        first = export(s, dataset_id=dataset, out=tmp_path / "exp1", fmt="paws")
    a = load_npz(first / "segments.npz")
    assert a["obs"].shape == (60, 64, 35) and a["qpos"].shape[:2] == (60, 64)

    move_to(tmp_path / "other-data")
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


def load_as_cpl_feedback_buffer(path, action_eps=1e-5):
    """What CPL's preference loader (FeedbackBuffer, its "old format" branch) does with a file, as
    its description gives it: open the .npz without pickles and require `label`; seeing
    `action_1`, stack obs_1/obs_2, action_1/action_2 and reward_1/reward_2 along the first axis
    (segment i is compared with segment N + i) and the scores as (1 - label, label); turn float64
    into float32; clip actions to +-(1 - action_eps). A pair's target is then 1.0 where the second
    segment's score is higher, 0.5 where the two are equal."""
    with open(path, "rb") as f:
        z = np.load(f, allow_pickle=False)
        assert "label" in z.files
        assert "action_1" in z.files  # the old format
        label = z["label"]
        data = {
            "obs": np.concatenate([z["obs_1"], z["obs_2"]]),
            "action": np.concatenate([z["action_1"], z["action_2"]]),
            "reward": np.concatenate([z["reward_1"], z["reward_2"]]),
            "label": np.concatenate([1 - label, label]),
        }
    data = {k: v.astype(np.float32) if v.dtype == np.float64 else v for k, v in data.items()}
    lim = 1 - action_eps
    data["action"] = np.clip(data["action"], -lim, lim)
    n = len(data["action"]) // 2
    first, second = data["label"][:n], data["label"][n:]
    target = 1.0 * (first < second) + 0.5 * (first == second)
    return data, target.astype(np.float32)


@pytest.mark.sim
def test_cpl_export_is_what_cpl_s_loader_expects(dataset, tmp_path):
    from trainer.labelling.oracle import label_oracle
    from trainer.labelling.teachers import TeacherConfig

    r = label_oracle(dataset, 200, TeacherConfig("return", equal_threshold=20.0), seed=3, scheme="uniform")
    with db.session() as s:
        out = export(s, dataset_id=dataset, out=tmp_path / "prefs.npz", fmt="cpl", batch_id=r.batch_id)
        ds = get_dataset(s, dataset)
        rows = store.label_rows(s, dataset_id=dataset, batch_id=r.batch_id)
    with np.load(out, allow_pickle=False) as z:
        raw = {k: z[k] for k in z.files}
    # keys, shapes and dtypes: float32 everywhere, so the loader's float64 stripping changes nothing
    assert set(raw) == {"obs_1", "action_1", "reward_1", "obs_2", "action_2", "reward_2", "label", "format_version"}
    assert int(raw["format_version"]) == 2
    for side in ("1", "2"):
        assert raw[f"obs_{side}"].shape == (200, 64, 35) and raw[f"action_{side}"].shape == (200, 64, 4)
        assert raw[f"reward_{side}"].shape == (200, 64)
    assert all(v.dtype == np.float32 for k, v in raw.items() if k != "format_version")
    assert raw["label"].shape == (200,)
    # actions inside (-1, 1): the loader's clip changes nothing
    data, target = load_as_cpl_feedback_buffer(out)
    assert np.abs(raw["action_1"]).max() < 1 and np.abs(raw["action_2"]).max() < 1
    np.testing.assert_array_equal(data["action"], np.concatenate([raw["action_1"], raw["action_2"]]))
    assert data["obs"].shape == (400, 64, 35) and data["reward"].shape == (400, 64)
    # label semantics: the loader's target is the store's choice (right 1, left 0, equal 0.5)
    expected = np.array([{"right": 1.0, "left": 0.0, "equal": 0.5}[x.choice] for x in rows], dtype=np.float32)
    np.testing.assert_array_equal(target, expected)
    np.testing.assert_array_equal(raw["label"], expected)
    assert {"left", "right", "equal"} <= {x.choice for x in rows}
    # the arrays are the dataset's own steps: segment 2's rewards and observations of every pair
    segs = segment_arrays(ds, ("obs", "reward"), indices=np.array([x.seg_2 for x in rows]))
    np.testing.assert_array_equal(raw["reward_2"], segs["reward"].astype(np.float32))
    np.testing.assert_array_equal(raw["obs_2"], segs["obs"].astype(np.float32))


@pytest.mark.sim
def test_export_refuses_existing_path_and_bad_format(dataset, tmp_path):
    from trainer.labelling.oracle import label_oracle
    from trainer.labelling.teachers import TeacherConfig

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


@pytest.mark.sim
def test_import_rejects_corrupt_export(dataset, tmp_path, monkeypatch, move_to):
    from trainer.labelling.oracle import label_oracle
    from trainer.labelling.teachers import TeacherConfig

    label_oracle(dataset, 4, TeacherConfig("expert"), seed=0)
    with db.session() as s:
        out = export(s, dataset_id=dataset, out=tmp_path / "e", fmt="paws")
    bad = tmp_path / "bad"
    shutil.copytree(out, bad)
    (bad / "segments.npz").write_bytes(b"not a zip file")
    move_to(tmp_path / "d2")
    with db.session() as s:
        with pytest.raises(CorruptDataError, match="cannot read array file"):
            import_export(s, bad)
        with pytest.raises(CorruptDataError, match="not a paws export folder"):
            import_export(s, tmp_path / "missing")
        from storage.datasets import list_datasets
        assert list_datasets(s) == []


# --- imports are checked whole and write once -------------------------------------------------

def _store_is_empty(s) -> None:
    from sqlmodel import select

    from storage import paths
    from storage.datasets import list_datasets
    from storage.models import Batch, Label, Labeller

    assert list_datasets(s) == []
    assert list(s.exec(select(Batch))) == [] and list(s.exec(select(Label))) == []
    assert list(s.exec(select(Labeller))) == []
    folders = paths.data_dir() / "datasets"
    assert not folders.exists() or list(folders.iterdir()) == []


def _exported_copy(dataset, tmp_path, name="bad"):
    from trainer.labelling.oracle import label_oracle
    from trainer.labelling.teachers import TeacherConfig

    label_oracle(dataset, 6, TeacherConfig("expert"), seed=0)
    label_oracle(dataset, 6, TeacherConfig("return"), seed=0)
    with db.session() as s:
        out = export(s, dataset_id=dataset, out=tmp_path / "e", fmt="paws")
    bad = tmp_path / name
    shutil.copytree(out, bad)
    return bad


def _edit_labels(folder, line, column, value):
    with open(folder / "labels.csv", newline="") as f:
        rows = list(csv.reader(f))
    rows[line - 1][LABEL_COLUMNS.index(column)] = value
    with open(folder / "labels.csv", "w", newline="") as f:
        csv.writer(f).writerows(rows)


@pytest.mark.parametrize("line, column, value, message", [
    (5, "choice", "maybe", "line 5: unknown choice 'maybe'; expected one of left, right, equal, skip"),
    (3, "seg_2", "60", "line 3: seg_2 60 is outside the export's 60 segments (0 to 59)"),
    (2, "seg_1", "-1", "line 2: seg_1 -1 is outside the export's 60 segments"),
    (4, "label", "1.0", "line 4: label '1.0' does not match choice"),
    (6, "answered_at", "yesterday", "line 6: answered_at 'yesterday' is not an ISO 8601 time"),
    (7, "labeller_kind", "robot", "line 7: unknown labeller_kind 'robot'"),
])
@pytest.mark.sim
def test_import_of_a_bad_label_table_registers_nothing(dataset, tmp_path, monkeypatch, line, column, value, message, move_to):
    bad = _exported_copy(dataset, tmp_path)
    if column == "label":  # a label that contradicts its row's choice
        with open(bad / "labels.csv", newline="") as f:
            choice = list(csv.DictReader(f))[line - 2]["choice"]
        value = "0.0" if choice == "right" else "1.0"
        message = f"line {line}: label '{value}' does not match choice '{choice}'"
    _edit_labels(bad, line, column, value)
    move_to(tmp_path / "d2")
    with db.session() as s:
        with pytest.raises(CorruptDataError, match=re.escape(message)):
            import_export(s, bad)
        _store_is_empty(s)


@pytest.mark.sim
def test_import_of_inconsistent_arrays_registers_nothing(dataset, tmp_path, monkeypatch, move_to):
    bad = _exported_copy(dataset, tmp_path)
    segs = load_npz(bad / "segments.npz")
    segs["reward"] = segs["reward"][:, :-1]  # (K, T - 1) beside (K, T, ...)
    save_npz(bad / "segments.npz", segs)
    move_to(tmp_path / "d2")
    with db.session() as s:
        with pytest.raises(CorruptDataError, match=re.escape("'reward' has shape (60, 63), expected (60, 64, ...)")):
            import_export(s, bad)
        _store_is_empty(s)
    segs = load_npz(tmp_path / "e" / "segments.npz")
    segs["level"] = segs["level"][:-1]
    save_npz(bad / "segments.npz", segs)
    with db.session() as s:
        with pytest.raises(CorruptDataError, match=re.escape("'level' has shape (59,), expected (60, ...)")):
            import_export(s, bad)
        _store_is_empty(s)


def test_batch_with_segments_outside_the_dataset_is_refused(dataset):
    from storage.labels import create_batch, list_batches

    with db.session() as s:
        with pytest.raises(ValueError, match=re.escape("pair 1: segments (3, 60) outside dataset")):
            create_batch(s, dataset_id=dataset, pairs=[(0, 1), (3, 60)], scheme="uniform", seed=0, name="x")
        s.rollback()
        assert list_batches(s, dataset) == []


def _cut_rollouts(folder):
    data = (folder / "rollouts.npz").read_bytes()
    (folder / "rollouts.npz").write_bytes(data[: len(data) // 2])  # cut off mid-file


def _segment_past_the_episodes(folder):
    segs = load_npz(folder / "segments.npz")
    segs["start"][5] = 250  # past the 250-step episodes
    save_npz(folder / "segments.npz", segs)


@pytest.mark.sim
@pytest.mark.parametrize("corrupt, message", [
    (_cut_rollouts, "cannot read array file"),
    (_segment_past_the_episodes, "segment 5 is .episode .*, start 250., outside"),
])
def test_oracle_on_corrupt_arrays_creates_no_batch(dataset, corrupt, message):
    from storage.datasets import dataset_folder
    from storage.labels import list_batches
    from trainer.labelling.oracle import label_oracle
    from trainer.labelling.teachers import TeacherConfig

    with db.session() as s:
        corrupt(dataset_folder(get_dataset(s, dataset)))
    with pytest.raises(CorruptDataError, match=message):
        label_oracle(dataset, 4, TeacherConfig("expert"), seed=0)
    with db.session() as s:
        assert list_batches(s, dataset) == []


def test_labelling_batch_of_a_missing_dataset_folder_creates_nothing(dataset):
    from storage.batchspec import BatchSpec, make_batch
    from storage.datasets import dataset_folder
    from storage.labels import list_batches

    with db.session() as s:
        shutil.rmtree(dataset_folder(get_dataset(s, dataset)))
        with pytest.raises(CorruptDataError, match="is missing"):
            make_batch(s, BatchSpec(dataset_id=dataset, n_pairs=4))
        s.rollback()
        assert list_batches(s, dataset) == []


# --- no leftovers from a failed export ---------------------------------------------------------

@pytest.mark.sim
def test_failed_download_export_leaves_no_temp_folder(dataset, tmp_path, monkeypatch):
    import tempfile

    from storage.export import export_download
    from storage.labels import draw_batch
    from trainer.labelling.oracle import label_oracle
    from trainer.labelling.teachers import TeacherConfig

    scratch = tmp_path / "scratch"
    scratch.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(scratch))
    with db.session() as s:
        batch = draw_batch(s, dataset_id=dataset, n_pairs=3, scheme="sparse", seed=0, name="unlabelled")
        s.commit()
        with pytest.raises(ValueError, match="has no labels to export"):
            export_download(s, batch_id=batch.id, fmt="cpl")
    assert list(scratch.iterdir()) == []
    label_oracle(dataset, 3, TeacherConfig("expert"), seed=0, batch_id=batch.id)
    with db.session() as s:
        zipped = export_download(s, batch_id=batch.id, fmt="paws")
    assert zipped.name == f"batch{batch.id}.zip" and [p.name for p in zipped.parent.iterdir()] == [zipped.name]


def test_failed_array_write_leaves_no_partial_file(tmp_path):
    with pytest.raises(Exception):  # noqa: B017  (whatever pickling raises for a lambda)
        save_npz(tmp_path / "a.npz", {"x": np.zeros(3), "f": np.array([lambda: 0], dtype=object)})
    assert list(tmp_path.iterdir()) == []


# --- the public reader, the card, the schemas, the versions ------------------------------------

FIXTURES = Path(__file__).parent / "fixtures"


@pytest.mark.sim
def test_load_export_round_trips_the_store_s_view_bit_for_bit(dataset, tmp_path):
    from trainer.labelling.oracle import label_oracle
    from trainer.labelling.teachers import TeacherConfig

    label_oracle(dataset, 12, TeacherConfig("expert"), seed=0)
    label_oracle(dataset, 12, TeacherConfig("return", equal_threshold=50.0), seed=0)
    with db.session() as s:
        out = export(s, dataset_id=dataset, out=tmp_path / "exp", fmt="paws")
        ds = get_dataset(s, dataset)
        prefs = store.preference_arrays(store.label_rows(s, dataset_id=dataset))
    view = segment_arrays(ds, ROLLOUT_STEP_KEYS)
    ex = load_export(out)
    assert sorted(ex.segments) == sorted(set(view) - {"episode", "start"})
    for k, v in ex.segments.items():
        assert v.dtype == view[k].dtype and v.shape == view[k].shape, k
        assert v.tobytes() == view[k].tobytes(), k
    for k in ("seg_1", "seg_2", "label"):
        assert ex.pairs[k].dtype == prefs[k].dtype and ex.pairs[k].tobytes() == prefs[k].tobytes(), k
    assert ex.metadata["format_version"] == 2 and ex.metadata["counts"]["labels"] == 24


@pytest.mark.sim
def test_load_export_needs_neither_sqlite_nor_the_simulator(dataset, tmp_path):
    from trainer.labelling.oracle import label_oracle
    from trainer.labelling.teachers import TeacherConfig

    label_oracle(dataset, 4, TeacherConfig("expert"), seed=0)
    with db.session() as s:
        out = export(s, dataset_id=dataset, out=tmp_path / "exp", fmt="paws")
    code = ("import sys; from storage.export_format import load_export; ex = load_export(sys.argv[1]); "
            "print(ex.segments['obs'].shape, len(ex.pairs['label'])); "
            "print(sorted(m for m in ('sqlite3', 'sqlalchemy', 'sqlmodel', 'mujoco', 'metaworld', 'torch') if m in sys.modules))")
    p = subprocess.run([sys.executable, "-c", code, str(out)], capture_output=True, text=True, check=True)
    assert p.stdout.splitlines() == ["(60, 64, 35) 4", "[]"]


@pytest.mark.sim
def test_export_card_and_schemas(dataset, tmp_path):
    import jsonschema

    from trainer.labelling.oracle import label_oracle
    from trainer.labelling.teachers import TeacherConfig

    label_oracle(dataset, 8, TeacherConfig("expert"), seed=0)
    label_oracle(dataset, 8, TeacherConfig("return", equal_threshold=50.0), seed=0)
    with db.session() as s:
        out = export(s, dataset_id=dataset, out=tmp_path / "exp", fmt="paws", command="paws export --dataset 1")
    meta = json.loads((out / "metadata.json").read_text())
    checker = jsonschema.Draft202012Validator
    meta_schema = json.loads((out / "schema" / "metadata.schema.json").read_text())
    row_schema = json.loads((out / "schema" / "labels.schema.json").read_text())
    checker.check_schema(meta_schema)
    checker(meta_schema, format_checker=checker.FORMAT_CHECKER).validate(meta)
    with open(out / "labels.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 16
    for r in rows:
        checker(row_schema, format_checker=checker.FORMAT_CHECKER).validate(r)
    # the schemas do reject what is wrong
    with pytest.raises(jsonschema.ValidationError):
        checker(row_schema).validate(dict(rows[0], choice="maybe"))
    with pytest.raises(jsonschema.ValidationError):
        checker(row_schema).validate(dict(rows[0], choice="left", label="1.0"))
    with pytest.raises(jsonschema.ValidationError):
        checker(meta_schema).validate(dict(meta, format_version=1))
    # the card is written from the metadata: task, levels, pairs, labellers, labels, version, command
    card = (out / "README.md").read_text()
    assert meta["statement"] == "open a door with a revolving joint by pulling its handle"
    for text in ("# door-open-v3: 16 preference labels over 60 segments", "format version 2",
                 "`paws export --dataset 1`", meta["statement"], "| 3 | scripted, ",
                 "batch `sparse-8-s0`: 8 pairs, sparse",
                 "By kind: oracle 2 labeller(s), 16 labels.", "skip 0 (0 %) over 8 pairs"):
        assert text in card, text
    assert [(e["kind"], e["labels"]) for e in meta["labellers"]] == [("oracle", 8), ("oracle", 8)]
    for e in meta["labellers"]:
        assert f"| {e['name']} | oracle | 8 | 0 | not measured |" in card
    dist = meta["label_distribution"]
    assert sum(dist.values()) == 16 and f"left {dist['left']} (" in card
    lvl = meta["levels"][3]
    assert f"| {lvl['episodes']} | {100 * lvl['success_rate']:.0f} % | {lvl['mean_return']:.0f} |" in card


def test_import_of_a_version_1_export_upgrades_it(tmp_path, monkeypatch, move_to):
    v1 = FIXTURES / "export-v1"
    assert json.loads((v1 / "metadata.json").read_text())["format_version"] == 1
    ex = load_export(v1)
    assert ex.metadata["format_version"] == 2 and ex.metadata["upgraded_from"] == 1
    assert ex.metadata["label_distribution"] == {"left": 4, "right": 1, "equal": 1, "skip": 0}
    assert ex.segments["obs"].shape == (6, 8, 35) and len(ex.pairs["label"]) == 6
    move_to(tmp_path / "d")
    with db.session() as s:
        ds = import_export(s, v1)
        assert ds.n_segments == 6
        again = export(s, dataset_id=ds.id, out=tmp_path / "v2", fmt="paws")
    assert json.loads((again / "metadata.json").read_text())["format_version"] == 2
    assert _labels_csv(again) == _labels_csv(v1)
    for k, v in load_npz(v1 / "segments.npz").items():
        np.testing.assert_array_equal(load_npz(again / "segments.npz")[k], v, err_msg=k)


def test_import_names_a_version_it_cannot_read(tmp_path, monkeypatch, move_to):
    move_to(tmp_path / "d")
    for version, message in ((3, "export format version 3 is newer than this PAWS Studio reads (up to 2)"),
                             (0, "unknown export format version 0; this PAWS Studio reads versions 1, 2")):
        folder = tmp_path / f"v{version}"
        shutil.copytree(FIXTURES / "export-v1", folder)
        meta = json.loads((folder / "metadata.json").read_text())
        (folder / "metadata.json").write_text(json.dumps(dict(meta, format_version=version)))
        with db.session() as s:
            with pytest.raises(CorruptDataError, match=re.escape(message)):
                import_export(s, folder)
            _store_is_empty(s)


def test_version_1_cpl_file_reads_without_rewards():
    z = load_cpl(FIXTURES / "cpl-v1.npz")
    assert sorted(z) == ["action_1", "action_2", "label", "obs_1", "obs_2"]
    assert z["obs_1"].shape == (6, 8, 35) and z["label"].dtype == np.float32


def test_export_vocabulary_and_task_statements_agree_with_the_store_and_the_tasks():
    from storage import export_format
    from storage.datasets import TASK_STATEMENTS
    from trainer.sim.envs import TASKS

    assert export_format.CHOICES == store.CHOICES
    assert export_format.LABEL_OF_CHOICE == {c: store.choice_to_label(c) for c in store.CHOICES if c != "skip"}
    assert sorted(TASK_STATEMENTS) == sorted(TASKS)
