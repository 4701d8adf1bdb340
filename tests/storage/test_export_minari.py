"""The `minari` export: loadable by `minari.load_dataset`, and `paws import` gives back the same
arrays and the same labels; bad input is one `error:` line, exit status 2, nothing stored."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from storage import db
from storage.datasets import ROLLOUT_EPISODE_KEYS, ROLLOUT_STEP_KEYS, get_dataset, list_datasets, load_rollouts, load_segments
from storage.export import LABEL_COLUMNS
from storage.export_minari import SIDE_FILES, dataset_id_for, export_minari, import_minari

minari = pytest.importorskip("minari")
PAWS = [sys.executable, "-m", "cli"]


def _labels(folder: Path) -> list[dict[str, str]]:
    with open(folder / SIDE_FILES["labels"], newline="") as f:
        return [{k: r[k] for k in LABEL_COLUMNS} for r in csv.DictReader(f)]


def _paws(*args: str, data: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ, PAWS_DATA_DIR=str(data))
    return subprocess.run(PAWS + list(args), capture_output=True, text=True, env=env, timeout=300)


@pytest.mark.sim
def test_minari_export_loads_in_minari_and_imports_back_the_same(dataset, tmp_path, monkeypatch):
    from trainer.labelling.oracle import label_oracle
    from trainer.labelling.teachers import TeacherConfig

    label_oracle(dataset, 12, TeacherConfig("expert"), seed=0)
    label_oracle(dataset, 12, TeacherConfig("return", equal_threshold=50.0), seed=0)
    with db.session() as s:
        ds = get_dataset(s, dataset)
        roll, segs = load_rollouts(ds), load_segments(ds)
        folder = export_minari(s, dataset_id=dataset, out=tmp_path / "minari-out")
    mid = dataset_id_for(ds)
    assert folder == tmp_path / "minari-out" / mid

    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari-out"))
    m = minari.load_dataset(mid)
    n_ep, horizon = roll["obs"].shape[:2]
    assert m.total_episodes == n_ep and m.total_steps == n_ep * horizon
    side = json.loads(m.storage.metadata["paws"])
    assert side["files"] == SIDE_FILES and all((folder / f).is_file() for f in side["files"].values())
    for ep in m.iterate_episodes():
        e = int(ep.id)
        np.testing.assert_array_equal(ep.observations[:horizon], roll["obs"][e])
        np.testing.assert_array_equal(ep.actions, roll["action"][e])
        np.testing.assert_allclose(ep.rewards, roll["reward"][e])
        assert not ep.terminations.any() and ep.truncations[-1] and not ep.truncations[:-1].any()
        np.testing.assert_array_equal(ep.infos["qpos"][:horizon], roll["qpos"][e])
        np.testing.assert_array_equal(ep.infos["layout"][0], roll["layout"][e])
        assert ep.infos["recorded"][:horizon].all() and not ep.infos["recorded"][horizon]

    other = tmp_path / "other-data"  # another data folder: the import stands on its own
    monkeypatch.setenv("PAWS_DATA_DIR", str(other))
    with db.session() as s:
        imported = import_minari(s, tmp_path / "minari-out")
        assert imported.source == "imported" and imported.n_segments == ds.n_segments
        roll2, segs2 = load_rollouts(imported), load_segments(imported)
        again = export_minari(s, dataset_id=imported.id, out=tmp_path / "minari-again")
    for k in (*ROLLOUT_STEP_KEYS, *ROLLOUT_EPISODE_KEYS):
        np.testing.assert_array_equal(roll2[k], roll[k], err_msg=k)
        assert roll2[k].dtype == roll[k].dtype, k
    for k in ("episode", "start"):
        np.testing.assert_array_equal(segs2[k], segs[k])
    assert _labels(again) == _labels(folder) and len(_labels(folder)) == 24


@pytest.mark.sim
@pytest.mark.slow
def test_minari_cli_round_trip_and_bad_input(dataset, tmp_path, monkeypatch):
    from trainer.labelling.oracle import label_oracle
    from trainer.labelling.teachers import TeacherConfig

    label_oracle(dataset, 6, TeacherConfig("expert"), seed=0)
    data = Path(os.environ["PAWS_DATA_DIR"])
    out = tmp_path / "m"
    p = _paws("export", "--dataset", str(dataset), "--out", str(out), "--format", "minari", data=data)
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip().splitlines()[-1].endswith(f"-d{dataset}-v0")

    p = _paws("export", "--dataset", str(dataset), "--out", str(out), "--format", "minari", data=data)
    assert (p.returncode, p.stderr.strip()) == (2, f"error: export path {out} already exists; choose a new path")
    p = _paws("export", "--dataset", str(dataset), "--out", str(tmp_path / "x"), "--format", "hdf", data=data)
    assert p.returncode == 2 and p.stderr.strip().startswith("error: unknown export format 'hdf'")
    assert "minari" in p.stderr and not (tmp_path / "x").exists()

    other = tmp_path / "other-data"
    p = _paws("import", str(out), data=other)
    assert p.returncode == 0, p.stderr
    new_id = int(p.stdout.strip().splitlines()[-1])

    (out / dataset_id_for_path(out) / SIDE_FILES["labels"]).unlink()  # a damaged export
    p = _paws("import", str(out), data=other)
    assert p.returncode == 2
    assert p.stderr.strip().splitlines() == [p.stderr.strip()] and p.stderr.startswith("error: ")
    assert "lacks its side file paws/labels.csv" in p.stderr
    monkeypatch.setenv("PAWS_DATA_DIR", str(other))
    with db.session() as s:  # nothing registered by the failed import
        assert [d.id for d in list_datasets(s)] == [new_id]


def dataset_id_for_path(out: Path) -> str:
    (found,) = out.glob("paws/*/data/metadata.json")
    return str(found.parent.parent.relative_to(out))
