"""Where a PAWS run put its weight (`paws inspect weights`) and what a run's curve gives over its first
steps (`paws inspect curve`; `trainer.learn.inspect`), on real runs."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from cli.main import app
from storage import db
from storage import runs as runstore
from storage.datasets import get_dataset, segment_arrays
from storage.runspec import RunSpec
from trainer.labelling.oracle import label_oracle
from trainer.labelling.teachers import TeacherConfig
from trainer.learn.inspect import NoCurve, NoWeights, curve_cuts, run_folder, shares, weight_shares
from trainer.service.train_job import train_in_process

TINY = {"steps": 10, "mlp_hidden": 16, "adv_max_steps": 20, "adv_min_steps": 20, "adv_check_every": 10,
        "policy": {"hidden": 16, "batch_segments": 4}, "eval": {"every": 10, "episodes": 1, "horizon": 20},
        "runtime": {"threads": 1}}


def test_shares_split_the_weight_by_group():
    w = np.array([1.0, 1.0, 2.0, 4.0])
    groups = np.array([0, 1, 1, 5])
    assert shares(w, groups, [(0, 1), (1, 2), (2, 10)]) == [0.125, 0.375, 0.5]
    assert shares(w, groups, [(6, 9)]) == [0.0]


def run(dataset: int, batch: int, algo: str) -> int:
    spec = RunSpec.make(dataset_id=dataset, algo=algo, seed=0, batch_id=batch,
                        options=TINY if algo == "paws" else {k: TINY[k] for k in ("steps", "policy", "eval", "runtime")})
    run_id, status = train_in_process(spec.to_json(), echo=False)
    assert status == "succeeded"
    return run_id


@pytest.mark.slow  # two tiny training runs
def test_a_paws_runs_weight_by_start_and_level_and_the_command(dataset):
    batch = label_oracle(dataset, 20, TeacherConfig("expert"), seed=0).batch_id
    paws_run, bc_run = run(dataset, batch, "paws"), run(dataset, batch, "bc")
    with db.session() as s:
        row = runstore.get_run(s, paws_run)
        folder, summary = runstore.run_folder(row), json.loads(row.summary_json)
        meta = segment_arrays(get_dataset(s, dataset), ())
    assert run_folder(str(paws_run)) == folder and run_folder(str(folder)) == folder

    w = weight_shares(folder)
    assert (w.run, w.algo, w.dataset_id, w.segments) == (folder.name, "paws", dataset, len(meta["start"]))
    assert w.n_eff == pytest.approx(summary["train/n_eff"]) and w.success == summary["eval/success_rate/max_smoothed"]
    levels = sorted(set(meta["level"].tolist()))
    assert w.by_level.groups == [f"L{lv}" for lv in levels]
    assert w.by_level.data == [round(float(np.mean(meta["level"] == lv)), 3) for lv in levels]
    assert w.by_start.data[0] == round(float(np.mean(meta["start"] < 32)), 3)
    for split in (w.by_start, w.by_level):
        assert sum(split.weight) == pytest.approx(1, abs=0.01) and sum(split.data) == pytest.approx(1, abs=0.01)
    # PAWS weights by its advantage model: not the data's own shares
    assert w.by_level.weight != w.by_level.data

    cli = CliRunner()
    out = cli.invoke(app, ["inspect", "weights", str(paws_run), "--json"])
    assert out.exit_code == 0, out.output
    assert json.loads(out.output)[0]["by_level"]["weight"] == w.by_level.weight
    text = cli.invoke(app, ["inspect", "weights", str(folder)]).output
    assert text.startswith(f"{folder.name}: paws on dataset {dataset}, n_eff ") and "  by level" in text

    with pytest.raises(NoWeights, match="holds no PAWS weights"):
        weight_shares(run_folder(str(bc_run)))
    for bad, said in [(str(bc_run), "holds no PAWS weights"), ("999", "no run with id 999"),
                      ("no/such/folder", "neither a run id nor a run folder")]:
        out = cli.invoke(app, ["inspect", "weights", bad])
        assert out.exit_code == 2 and out.output.startswith("error: ") and said in out.output, out.output


@pytest.mark.slow  # a tiny training run
def test_a_runs_curve_up_to_each_budget_of_steps_and_the_command(dataset, tmp_path):
    batch = label_oracle(dataset, 20, TeacherConfig("expert"), seed=0).batch_id
    spec = RunSpec.make(dataset_id=dataset, algo="bc", seed=0, batch_id=batch,
                        options={**{k: TINY[k] for k in ("policy", "runtime")}, "steps": 50,
                                 "eval": {**TINY["eval"], "window": 2}})
    run_id, status = train_in_process(spec.to_json(), echo=False)
    assert status == "succeeded"
    with db.session() as s:
        row = runstore.get_run(s, run_id)
        folder, summary = runstore.run_folder(row), json.loads(row.summary_json)
    points = [json.loads(x) for x in (folder / "metrics.jsonl").read_text().splitlines()]
    success = [p["eval/success_rate"] for p in points if "eval/success_rate" in p]
    returns = [p["eval/return"] for p in points if "eval/return" in p]
    assert len(returns) == 5  # a point every 10 steps

    c = curve_cuts(folder, 20)
    assert (c.run, c.algo, c.dataset_id, c.steps, c.every, c.window) == (folder.name, "bc", dataset, 50, 10, 2)
    assert [k.steps for k in c.cuts] == [20, 40, 50]
    first = c.cuts[0]  # the first two points, one window of two
    assert first.return_max_smoothed == pytest.approx(np.mean(returns[:2])) and first.return_last == returns[1]
    assert first.success_max_smoothed == pytest.approx(np.mean(success[:2]))
    last = c.cuts[-1]  # the whole curve: the run's own summary
    assert last.return_max_smoothed == pytest.approx(summary["eval/return/max_smoothed"])
    assert last.success_max_smoothed == pytest.approx(summary["eval/success_rate/max_smoothed"])
    assert last.return_last == pytest.approx(summary["eval/return/last"])

    cli = CliRunner()
    out = cli.invoke(app, ["inspect", "curve", str(run_id), "--every", "20", "--json"])
    assert out.exit_code == 0, out.output
    assert [k["steps"] for k in json.loads(out.output)[0]["cuts"]] == [20, 40, 50]
    text = cli.invoke(app, ["inspect", "curve", str(folder), "--every", "40"]).output
    assert text.startswith(f"{folder.name}: bc on dataset {dataset}, evaluated every 10 steps to 50 ")
    assert [line.split()[0] for line in text.splitlines()[2:]] == ["40", "50"]

    bare = tmp_path / "bare"
    bare.mkdir()
    with pytest.raises(NoCurve, match="no config.json"):
        curve_cuts(bare, 20)
    (bare / "config.json").write_text((folder / "config.json").read_text())
    with pytest.raises(NoCurve, match="no evaluation point yet"):
        curve_cuts(bare, 20)
    for args, said in [([str(bare)], "no evaluation point yet"), (["999"], "no run with id 999"),
                       ([str(run_id), "--every", "0"], "--every")]:
        out = cli.invoke(app, ["inspect", "curve", *args])
        assert out.exit_code == 2 and said in out.output, out.output
