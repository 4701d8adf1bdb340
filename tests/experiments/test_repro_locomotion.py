"""The reproduction on locomotion (the paper's Table 2): returns instead of success, PAWS's lead
per task paired by seed, the goal per task, and per-algorithm options from the command line."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

import experiments.repro.page
from experiments.repro.locomotion import return_goal_lines, return_lead_lines, return_table
from experiments.repro.matrix import parse_algo_options
from experiments.repro.page import page_summary, write
from experiments.repro.pairing import by_domain, metric_of
from experiments.repro.paper import PAPER_TABLE2
from experiments.repro.run import settings_of
from trainer.service.sweep import Plan, RunKey

LOCO = ["Hopper-v5", "Walker2d-v5"]
ALGOS = ["paws", "bc", "cpl"]


def row(task: str, algo: str, seed: int, ret: float, *, digest: str = "d", variant: str = "default",
        pairs: int = 500) -> dict:
    return {"key": f"{task}/{algo}/n{pairs}/s{seed}/{variant}", "task": task, "algo": algo, "seed": seed,
            "pairs": pairs, "variant": variant, "status": "succeeded", "data_digest": digest,
            "summary": {"eval/return/max_smoothed": ret, "eval/return/last": ret - 10,
                        "eval/success_rate/max_smoothed": 0.0}}


def args(**kw) -> argparse.Namespace:
    base = dict(tasks=LOCO, algos=ALGOS, teachers=[], teacher_seeds=[0], few_label_algos=[], seeds=[0, 1, 2],
                pairs=500, few_pairs=50, ablation_task="", neff=[], stop_on_train=False, package_defaults=True,
                out=Path("experiments/table2"), page=None)
    return argparse.Namespace(**{**base, **kw})


# --- the paper's Table 2 and the metric by domain --------------------------------------------------

def test_the_papers_table2_is_read_per_method_at_50_and_500():
    assert PAPER_TABLE2["Hopper-v5"]["paws"] == (512, 637)
    assert PAPER_TABLE2["HalfCheetah-v5"]["dppo"] == (-90, -97)
    assert PAPER_TABLE2["Walker2d-v5"]["paws-transformer"] == (208, 997)
    from experiments.level_table import PAPER_TABLE2 as levels  # the levels' range: BC's and the best return
    for task, (bc, best) in levels.items():
        at500 = {a: v[1] for a, v in PAPER_TABLE2[task].items()}
        assert at500["bc"] == bc and max(at500.values()) == best


def test_locomotion_reports_return_and_metaworld_success():
    assert metric_of("Hopper-v5") == "eval/return/max_smoothed"
    assert metric_of("door-open-v3") == "eval/success_rate/max_smoothed"
    a = args(tasks=["door-open-v3", "Hopper-v5"])
    mw, loco = by_domain(a)
    assert mw.tasks == ["door-open-v3"] and loco.tasks == ["Hopper-v5"] and a.tasks == ["door-open-v3", "Hopper-v5"]
    only_mw = args(tasks=["door-open-v3"])
    assert by_domain(only_mw) == (only_mw, None)
    assert by_domain(args())[0] is None


# --- the tables ----------------------------------------------------------------------------------

def test_table2_is_each_tasks_return_over_its_own_whole_seeds_with_the_paper_beside():
    rows = [row("Hopper-v5", a, s, r) for a, rs in (("paws", (600, 700)), ("bc", (400, 500)), ("cpl", (450, 450)))
            for s, r in enumerate(rs)]
    rows += [row("Hopper-v5", "paws", 2, 0.0)]  # seed 2: only PAWS ran, so not in the table
    rows += [row("Walker2d-v5", a, 1, 300.0) for a in ALGOS]  # Walker2d's whole seed is 1 alone
    table = return_table(rows, LOCO, ALGOS, 500)
    assert table[0] == "| task | seeds | PAWS-MLP | BC | CPL | paper PAWS-MLP / BC / CPL |"
    # 600 and 700: mean 650, sd 70.7, 2 SE = 100
    assert table[2] == "| Hopper-v5 | 0, 1 | 650 ± 100 | 450 ± 100 | 450 ± 0 | 637 / 401 / 398 |"
    assert table[3] == "| Walker2d-v5 | 1 | 300 | 300 | 300 | 1023 / 266 / 446 |"
    assert len(table) == 4  # no mean over tasks of different scales
    assert return_table(rows, LOCO, ALGOS, 50) == []
    assert return_table(rows, LOCO, ALGOS, 500)[2] != return_table(
        [dict(r, summary={"eval/return/max_smoothed": 1.0}) for r in rows], LOCO, ALGOS, 500)[2]


def test_paws_lead_is_paired_by_seed_within_one_dataset():
    rows = [row("Hopper-v5", "paws", s, r) for s, r in ((0, 600), (1, 500), (2, 900))]
    rows += [row("Hopper-v5", "bc", s, r) for s, r in ((0, 500), (1, 520))]
    rows += [row("Hopper-v5", "bc", 2, 100, digest="another")]  # seed 2's pair is on two datasets: left out
    rows += [row("Hopper-v5", "cpl", 0, 400)]
    table = return_lead_lines(rows, LOCO, ALGOS, 500)
    assert table[0] == "| task | PAWS-MLP minus | lead (return, mean ± 2 SE over seeds) | seeds ahead | paper |"
    # leads +100 and -20: mean +40, sd 84.9, 2 SE 120; the paper's PAWS minus BC at 500: 637 - 401
    assert table[2] == "| Hopper-v5 | BC | +40 ± 120 | 1 of 2 | +236 |"
    assert table[3] == "| Hopper-v5 | CPL | +200 | 1 of 1 | +239 |"
    assert len([line for line in table if line.startswith("| Hopper")]) == 2
    assert table[-1].endswith("the other in fp32: Hopper-v5 BC seed 2.")
    assert return_lead_lines(rows, LOCO, ["bc", "cpl"], 500) == []  # no PAWS, no leads


@pytest.mark.parametrize("cpl, verdict, behind, where", [
    ((450, 460), "yes", "-", "2 above 0"),
    ((650, 560), "no",  # leads -50 and +40: mean -5, 2 SE 90
     "CPL (-5 ± 90)", "1 above 0, 1 across 0"),
])
def test_the_goal_is_paws_at_least_every_other_method_per_task(cpl, verdict, behind, where):
    rows = [row("Hopper-v5", "paws", s, r) for s, r in ((0, 600), (1, 600))]
    rows += [row("Hopper-v5", "bc", s, 400) for s in (0, 1)]
    rows += [row("Hopper-v5", "cpl", s, r) for s, r in enumerate(cpl)]
    goal = return_goal_lines(rows, LOCO, ALGOS, 500)
    assert goal[0] == "| task | PAWS-MLP ≥ every other | behind | leads' intervals |"
    assert goal[2] == f"| Hopper-v5 | {verdict} | {behind} | {where} |"
    assert len(goal) == 3  # Walker2d has no pair yet


def test_the_goal_waits_while_an_algorithm_has_no_paired_seed():
    rows = [row("Hopper-v5", "paws", 0, 600), row("Hopper-v5", "bc", 0, 700)]
    goal = return_goal_lines(rows, LOCO, ALGOS, 500)
    assert goal[2] == "| Hopper-v5 | - (CPL: no paired seed yet) | BC (-100) | 1 on one seed |"


def test_the_locomotion_page_block_has_table2_and_leads_but_no_success_or_metaworld_goals():
    rows = [row(t, a, s, 500.0 + 100 * (a == "paws") + s) for t in LOCO for a in ALGOS for s in (0, 1, 2)]
    text = page_summary(rows, args())
    assert text.startswith("18 of the 18 runs have finished (`experiments/table2/results.md`")
    assert "| Hopper-v5 | 0, 1, 2 | 601 ± 1 | 501 ± 1 | 501 ± 1 | 637 / 401 / 398 |" in text
    assert "| Walker2d-v5 | CPL | +100 ± 0 | 3 of 3 | +577 |" in text
    assert "| Walker2d-v5 | yes | - | 2 above 0 |" in text
    assert "success" not in text and "| goal |" not in text and "+20" not in text
    assert "mean of the tasks" not in text


def test_with_locomotion_tasks_beside_them_the_metaworld_tables_are_as_without():
    mw_rows = [dict(row(t, a, s, 0.0), summary={"eval/success_rate/max_smoothed": 0.5 + 0.1 * s})
               for t in ("door-open-v3", "drawer-open-v3") for a in ALGOS for s in (0, 1)]
    loco_rows = [row("Hopper-v5", a, s, 500.0) for a in ALGOS for s in (0, 1)]
    mw = args(tasks=["door-open-v3", "drawer-open-v3"], seeds=[0, 1])
    both = args(tasks=["door-open-v3", "drawer-open-v3", "Hopper-v5"], seeds=[0, 1])
    alone = page_summary(mw_rows, mw).split("\n", 1)[1]
    mixed = page_summary(mw_rows + loco_rows, both).split("\n", 1)[1]
    assert mixed.startswith(alone.rstrip("\n")) and "| door-open-v3 | 55 ± 10 |" in alone
    assert "| Hopper-v5 | 0, 1 | 500 ± 0 |" in mixed.removeprefix(alone.rstrip("\n"))


def test_the_report_writes_the_locomotion_page_and_its_plot(tmp_path, monkeypatch):
    monkeypatch.setattr(experiments.repro.page, "data_table", lambda plan, rows, levels: ["(datasets)"])
    rows = [row("Hopper-v5", a, s, 500.0 + s) for a in ALGOS for s in (0, 1)]
    page = tmp_path / "locomotion.md"
    page.write_text("# Table 2\n")
    a = args(tasks=["Hopper-v5"], seeds=[0, 1], out=tmp_path, page=page)
    md = write(rows, a, Plan(tmp_path / "plan.json"), save_rows=False)
    text = page.read_text()
    assert "<!-- repro-results:begin -->" in text and "repro-returns" not in text  # Table 5 is MetaWorld's
    assert "| Hopper-v5 | 0, 1 | 500 ± 1 | 500 ± 1 | 500 ± 1 | 637 / 401 / 398 |" in text
    assert "| Hopper-v5 | PAWS-MLP | 500 | default | 500 ± 1 | 490 ± 1 | 2 | 637 |" in md
    assert "| Hopper-v5 | PAWS-MLP | 500 | 501 |" in md  # every seed's return
    assert (tmp_path / "return_vs_preferences.png").is_file()
    assert not (tmp_path / "success_vs_preferences.png").exists()
    write([], a, Plan(tmp_path / "plan.json"), save_rows=False)  # no run yet: no success plot either
    assert not (tmp_path / "success_vs_preferences.png").exists()


def test_a_views_documents_hold_only_its_own_runs(tmp_path, monkeypatch):
    """Views share --out's results.json; a view's results.md and page block are of its matrix's runs."""
    monkeypatch.setattr(experiments.repro.page, "dataset_levels", lambda plan, tasks: {t: [] for t in tasks})
    monkeypatch.setattr(experiments.repro.page, "data_table", lambda plan, rows, levels: [f"(datasets of {list(levels)})"])
    rows = [row(t, a, s, 500.0) for t in LOCO for a in ALGOS for s in (0, 1)]
    page = tmp_path / "page.md"
    page.write_text("# Table 2\n")
    a = args(tasks=["Walker2d-v5"], algos=["paws", "bc"], seeds=[0, 1], out=tmp_path, page=page, view="walker")
    md = write(rows, a, Plan(tmp_path / "plan.json"), save_rows=False)
    assert "4 runs finished" in md and "(datasets of ['Walker2d-v5'])" in md
    assert "Hopper-v5" not in md and "| CPL |" not in md
    assert "4 of the 4 runs have finished" in page.read_text() and "Hopper-v5" not in page.read_text()
    assert (tmp_path / "results-walker.md").is_file() and not (tmp_path / "results.md").exists()


def test_a_view_of_the_neff_ablation_alone_has_no_main_table():
    """Fig. 3c's view: no algorithm at the main size, PAWS at 50 preferences and its n_eff sweep."""
    rows = [{**row("lever-pull-v3", "paws", s, 0.0, variant=v, pairs=n),
             "summary": {"eval/success_rate/max_smoothed": x}}
            for s in (0, 1) for n, v, x in ((500, "default", 0.5), (50, "default", 0.3), (50, "neff=0.5", 0.4))]
    a = args(tasks=["lever-pull-v3"], algos=[], few_label_algos=["paws"], seeds=[0, 1], ablation_task="lever-pull-v3",
             ablation_pairs=50, neff=[0.1, 0.5])
    text = page_summary(rows, a)
    assert text.startswith("4 of the 4 runs have finished")  # PAWS at 500 is Table 1's, not this view's
    assert "500 preferences, success" not in text and "| PAWS-MLP |" not in text
    assert "| 0.5 | 40 ± 0 | 2 | +10.0 ± 0.0 | 2 of 2 |" in text


def test_before_any_seed_is_whole_the_page_shows_the_runs_so_far():
    rows = [{**row("door-open-v3", a, 0, 0.0), "summary": {"eval/success_rate/max_smoothed": x}}
            for a, x in (("paws", 0.8), ("bc", 0.5))]
    a = args(tasks=["door-open-v3", "drawer-open-v3"], seeds=[0])
    text = page_summary(rows, a)
    assert "No seed is done for every task and algorithm yet" in text
    assert "| door-open-v3 | PAWS-MLP | 80 |" in text and "| door-open-v3 | CPL | - |" in text
    assert "drawer-open-v3 |" not in text  # no run of it yet
    rows += [{**r, "key": r["key"].replace("door", "drawer"), "task": "drawer-open-v3"} for r in rows]
    rows += [{**r, "key": r["key"].replace("/bc/", "/cpl/"), "algo": "cpl"} for r in rows if r["algo"] == "bc"]
    assert "No seed is done" not in page_summary(rows, a)  # seed 0 is whole: the main table instead


# --- per-algorithm options -------------------------------------------------------------------------

KNOWN = ["paws", "paws-state", "bc", "cpl", "piql"]


def test_algo_options_are_json_objects_per_algorithm_and_merge_when_repeated():
    got = parse_algo_options(['paws={"target_neff": 0.3}', 'paws-state={"target_neff": 0.3}',
                                    'paws={"eval": {"episodes": 2}}', 'paws={"target_neff": 0.2}'], KNOWN)
    assert got == {"paws": {"target_neff": 0.2, "eval": {"episodes": 2}}, "paws-state": {"target_neff": 0.3}}
    assert parse_algo_options([], KNOWN) == {}


@pytest.mark.parametrize("value, said", [
    ('nope={"target_neff": 0.3}', "unknown algorithm 'nope'"),
    ('{"target_neff": 0.3}', "give ALGO=JSON"),
    ("paws={target_neff: 0.3}", "not JSON"),
    ("paws=[0.3]", "must be a JSON object"),
    ('bc={"target_neff": 0.3}', "unknown option 'target_neff'"),  # BC has no n_eff
    ('paws={"target_neff": "high"}', "'target_neff' must be a finite number"),
])
def test_a_wrong_algo_option_is_refused_with_what_is_wrong(value, said):
    with pytest.raises(ValueError, match="--algo-option") as e:
        parse_algo_options([value], KNOWN)
    assert said in str(e.value)


def test_the_algo_options_reach_only_their_algorithms_runs_and_the_plan():
    a = argparse.Namespace(behaviour="checkpoints", episodes_per_level=250, segments=10000, preset="cpu",
                           option='{"steps": 50}')
    settings = settings_of(a, parse_algo_options(['paws={"target_neff": 0.3}'], KNOWN))
    paws = settings.run_options(RunKey("Hopper-v5", "paws", 500, 0))
    bc = settings.run_options(RunKey("Hopper-v5", "bc", 500, 0))
    assert paws["target_neff"] == 0.3 and paws["steps"] == 50
    assert "target_neff" not in bc and bc["steps"] == 50
    assert settings.record()["algo_options"] == {"paws": {"target_neff": 0.3}}
    assert "algo_options" not in settings_of(a, {}).record()  # older plans resume as they were


def test_the_table2_make_target_runs_paws_at_the_papers_neff_on_locomotion():
    make = (Path(__file__).resolve().parents[2] / "Makefile").read_text()
    block = make[make.index("TABLE2_DIR ?="):make.index("table2: setup")]
    for needed in ("--package-defaults", "HalfCheetah-v5 Hopper-v5 Walker2d-v5", "--algos paws paws-state bc cpl piql",
                   "--seeds 0 1 2", "--out experiments/table2", "--teachers --few-label-algos --ablation-task ''"):
        assert needed in block, needed
    opts = [part.split("'")[1] for part in block.split("--algo-option ")[1:]]
    assert parse_algo_options(opts, KNOWN) == {"paws": {"target_neff": 0.3}, "paws-state": {"target_neff": 0.3}}
    assert "--page docs/results/locomotion.md" in make[make.index("report: setup"):]
