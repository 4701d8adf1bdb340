"""The store's side of a method comparison: its runs and jobs queued together after every run is
validated, the table and the leads paired by seed (checked by hand on known summaries), status
and run counts as runs end, and cancelling."""

from __future__ import annotations

import json
import math

import pytest

from storage import comparisons as cmp
from storage import db, jobs
from storage import labels as store
from storage import runs as runstore
from storage.models import Dataset, row_id

pytestmark = pytest.mark.backends  # each test runs on SQLite and on PostgreSQL


def _dataset_and_batch(s) -> tuple[int, int]:
    ds = Dataset(name="d", task="door-open-v3", path="datasets/d", segment_len=64, horizon=250,
                 n_episodes=1, n_segments=10, seed=0)
    s.add(ds)
    s.flush()
    batch = store.create_batch(s, dataset_id=row_id(ds), pairs=[(0, 1), (2, 3)], scheme="sparse", seed=0, name="b")
    s.commit()
    return row_id(ds), row_id(batch)


def _queue(s, dataset_id: int, batch_id: int, algos=("paws", "bc"), seeds=(0, 1, 2), **kw):
    request = {"labels": {"batch_id": batch_id}, "algos": list(algos), "seeds": list(seeds), "preset": "cpu",
               "options": kw.get("options", {})}
    specs = cmp.run_specs(dataset_id=dataset_id, labels={"batch_id": batch_id}, algos=algos, seeds=seeds, **kw)
    return cmp.queue_comparison(s, specs, request=request)


def _finish(s, run, success: float, ret: float, status: str = "succeeded") -> None:
    runstore.finish_run(s, row_id(run), status, summary={cmp.METRICS["success"]: success,
                                                         cmp.METRICS["return"]: ret})
    s.commit()


def test_mean_2se_is_the_sample_standard_error_doubled():
    m, se, n = cmp.mean_2se([0.2, 0.4, 0.9, None, math.nan])
    assert n == 3 and m == pytest.approx(0.5)
    assert se == pytest.approx(2 * math.sqrt(((0.3**2) + (0.1**2) + (0.4**2)) / 2) / math.sqrt(3))
    assert cmp.mean_2se([0.3])[0] == 0.3 and math.isnan(cmp.mean_2se([0.3])[1])
    assert cmp.mean_2se([])[2] == 0


def test_a_comparison_queues_one_run_and_job_per_algorithm_and_seed(data_dir):
    with db.session() as s:
        ds, batch = _dataset_and_batch(s)
        row, runs = _queue(s, ds, batch, options={"steps": 5}, algo_options={"paws": {"adv_max_steps": 3}})
        assert [(r.algo, r.seed) for r in runs] == [(a, k) for a in ("paws", "bc") for k in (0, 1, 2)]
        assert all(r.status == "queued" and r.job_id is not None for r in runs)
        assert {j.kind for j in jobs.list_jobs(s)} == {"train"} and len(jobs.list_jobs(s)) == 6
        configs = {r.algo: json.loads(r.config_json) for r in runs}
        assert configs["paws"]["options"] == {"steps": 5, "adv_max_steps": 3}
        assert configs["bc"]["options"] == {"steps": 5}
        assert configs["bc"]["data"] == {"dataset_id": ds, "batch_id": batch}
        d = cmp.describe(s, cmp.get_comparison(s, row_id(row)))
        assert d["status"] == "queued" and d["runs"] == {"done": 0, "queued": 6, "running": 0, "failed": 0,
                                                         "cancelled": 0}
        assert [t["seeds"] for t in d["table"]] == [0, 0] and d["table"][0]["success_mean"] is None
        assert [c.id for c in cmp.list_comparisons(s, dataset_id=ds)] == [row.id]


@pytest.mark.parametrize("kw, message", [
    ({"algos": ()}, "at least one algorithm"),
    ({"seeds": ()}, "at least one seed"),
    ({"algos": ("paws", "paws")}, "algorithm named twice: paws"),
    ({"seeds": (1, 1)}, "seed named twice: 1"),
    ({"algos": ("nope",)}, "unknown algorithm 'nope'"),
    ({"options": {"adv_max_steps": 3}}, "bc: unknown option 'adv_max_steps'"),
    ({"options": {"seed": 3}}, "option 'seed' is not for a comparison"),
    ({"algo_options": {"piql": {"steps": 1}}}, "does not run: piql"),
    ({"seeds": tuple(range(101))}, "over 200 runs"),
])
def test_a_bad_comparison_is_refused_before_anything_is_stored(data_dir, kw, message):
    with db.session() as s:
        ds, batch = _dataset_and_batch(s)
        with pytest.raises(ValueError, match=message):
            _queue(s, ds, batch, **kw)
        assert runstore.list_runs(s) == [] and cmp.list_comparisons(s) == []


def test_a_batch_of_another_dataset_stores_nothing(data_dir):
    with db.session() as s:
        ds, _ = _dataset_and_batch(s)
        _, theirs = _dataset_and_batch_named(s, "other")
        with pytest.raises(ValueError, match=f"batch {theirs} is not a batch of dataset {ds}"):
            _queue(s, ds, theirs)
        assert runstore.list_runs(s) == [] and cmp.list_comparisons(s) == []


def _dataset_and_batch_named(s, name: str) -> tuple[int, int]:
    ds = Dataset(name=name, task="door-open-v3", path=f"datasets/{name}", segment_len=64, horizon=250,
                 n_episodes=1, n_segments=10, seed=0)
    s.add(ds)
    s.flush()
    batch = store.create_batch(s, dataset_id=row_id(ds), pairs=[(0, 1)], scheme="sparse", seed=0, name=name)
    s.commit()
    return row_id(ds), row_id(batch)


def test_the_table_and_the_leads_paired_by_seed(data_dir):
    success = {("paws", 0): 0.9, ("paws", 1): 0.7, ("paws", 2): 0.8,
               ("bc", 0): 0.5, ("bc", 1): 0.6}  # bc seed 2 fails: seed 2 is not paired
    with db.session() as s:
        ds, batch = _dataset_and_batch(s)
        row, runs = _queue(s, ds, batch, algos=("paws", "bc", "cpl"), seeds=(0, 1, 2))
        for r in runs:
            if (r.algo, r.seed) in success:
                _finish(s, r, success[(r.algo, r.seed)], 100 * success[(r.algo, r.seed)])
            elif r.algo == "bc":
                runstore.finish_run(s, row_id(r), "failed", error="boom")
        s.commit()
        d = cmp.describe(s, cmp.get_comparison(s, row_id(row)))
        assert d["status"] == "running"  # cpl's runs are still queued
        assert d["runs"] == {"done": 5, "queued": 3, "running": 0, "failed": 1, "cancelled": 0}
        paws, bc, cpl = d["table"]
        assert (paws["algo"], paws["seeds"], bc["seeds"], cpl["seeds"]) == ("paws", 3, 2, 0)
        m, se, _ = cmp.mean_2se([0.9, 0.7, 0.8])
        assert paws["success_mean"] == pytest.approx(m) and paws["success_2se"] == pytest.approx(se)
        assert paws["return_mean"] == pytest.approx(80.0) and bc["success_mean"] == pytest.approx(0.55)
        assert cpl["success_mean"] is None and cpl["success_2se"] is None
        over_bc, over_cpl = d["leads"]
        assert (over_bc["algo"], over_bc["baseline"], over_bc["seeds"], over_bc["ahead"]) == ("bc", "paws", 2, 2)
        lm, lse, _ = cmp.mean_2se([0.9 - 0.5, 0.7 - 0.6])
        assert over_bc["success_lead_mean"] == pytest.approx(lm) and over_bc["success_lead_2se"] == pytest.approx(lse)
        assert over_bc["return_lead_mean"] == pytest.approx(100 * lm)
        assert (over_cpl["seeds"], over_cpl["success_lead_mean"]) == (0, None)
        assert [(x["algo"], x["seed"], x["success"]) for x in d["run_list"]][:2] == [("paws", 0, 0.9), ("paws", 1, 0.7)]


def test_no_paws_no_leads_and_default_algorithms_come_from_the_registry(monkeypatch):
    assert cmp.leads([], ["bc", "cpl"]) == []
    assert cmp.default_algos()[0] == "paws" and "bc" in cmp.default_algos()
    assert not any(a.startswith("paws-") for a in cmp.default_algos())
    from storage import runspec

    monkeypatch.setattr(runspec, "ALGO_NAMES", (*runspec.ALGO_NAMES, "newalgo"))
    assert "newalgo" in cmp.default_algos()


def test_cancel_ends_the_queued_runs_and_their_jobs_and_keeps_the_finished(data_dir):
    with db.session() as s:
        ds, batch = _dataset_and_batch(s)
        row, runs = _queue(s, ds, batch, algos=("bc",), seeds=(0, 1))
        _finish(s, runs[0], 0.5, 10.0)
        cmp.cancel(s, row_id(row))
        d = cmp.describe(s, cmp.get_comparison(s, row_id(row)))
        assert d["status"] == "cancelled" and d["runs"]["done"] == 1 and d["runs"]["cancelled"] == 1
        assert jobs.get(s, job_id=runs[1].job_id).status == "cancelled"
        assert d["table"][0]["seeds"] == 1 and d["table"][0]["success_mean"] == 0.5
    with db.session() as s, pytest.raises(cmp.ComparisonNotFound):
        cmp.get_comparison(s, 999)
