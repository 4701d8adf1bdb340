"""The reproduction's summary: the main table over whole seeds, the paired sections and the verdict."""

from __future__ import annotations

import pytest

from experiments.repro.pairing import complete_seeds, run_data
from experiments.repro.tables import main_table, stops_table

TASKS = ["door-open-v3", "drawer-open-v3"]
ALGOS = ["paws", "bc"]


def row(task: str, algo: str, seed: int, success: float, *, variant: str = "default") -> dict:
    return {"task": task, "algo": algo, "seed": seed, "pairs": 500, "variant": variant, "status": "succeeded",
            "summary": {"eval/success_rate/max_smoothed": success}}


def test_the_main_table_is_over_the_seeds_done_for_every_task_and_algorithm():
    rows = [row(t, a, s, 0.5 + 0.1 * s) for t in TASKS for a in ALGOS for s in (0, 1)]
    rows += [row(t, "paws", 2, 0.0) for t in TASKS]  # seed 2: BC not done, so not in the table
    rows += [row("door-open-v3", "bc", 3, 0.0)]
    rows += [row(t, "paws", 0, 0.0, variant="stop=train") for t in TASKS]
    assert complete_seeds(rows, TASKS, ALGOS, 500) == [0, 1]
    table = main_table(rows, TASKS, ALGOS, 500)
    assert table[0] == "| task | PAWS-MLP | BC | paper PAWS-MLP / BC |"
    # 0.5 and 0.6: mean 55, sd 0.0707, 2 SE = 10 points
    assert table[2] == "| door-open-v3 | 55 ± 10 | 55 ± 10 | 98 / 52 |"
    assert table[3] == "| drawer-open-v3 | 55 ± 10 | 55 ± 10 | 75 / 60 |"
    assert table[4] == "| mean of the tasks | 55 | 55 | 86 / 56 |"


def test_with_eq3_picked_the_tables_stand_paws_on_its_eq3_runs():
    from experiments.repro.tables import seed_table

    rows = [row(t, a, s, 0.5) for t in TASKS for a in ALGOS for s in (0, 1)]
    rows += [row(t, "paws", s, 0.7, variant="stop=train") for t in TASKS for s in (0, 1, 2)]
    rows += [row(t, "bc", 2, 0.5) for t in TASKS]  # seed 2: PAWS has only its Eq. 3 runs
    assert complete_seeds(rows, TASKS, ALGOS, 500) == [0, 1]
    assert complete_seeds(rows, TASKS, ALGOS, 500, {"paws": "stop=train"}) == [0, 1, 2]
    assert main_table(rows, TASKS, ALGOS, 500, {"paws": "stop=train"})[2] == "| door-open-v3 | 70 ± 0 | 50 ± 0 | 98 / 52 |"
    assert seed_table(rows, TASKS, ALGOS, 500, {"paws": "stop=train"})[2] == "| door-open-v3 | PAWS-MLP | 70 | 70 | 70 |"


def test_paws_state_stands_on_its_eq3_runs_once_they_cover_the_main_tables_seeds():
    import argparse

    from experiments.repro.page import paired_sections
    from experiments.repro.pairing import standing

    args = argparse.Namespace(tasks=TASKS, algos=["paws", "paws-state", "bc"], pairs=500, few_pairs=50,
                              seeds=[0, 1], stop_on_train=True, ablation_task="")
    rows = [dict(row(t, a, s, 0.5), pairs=n, data_digest="d") for t in TASKS for s in (0, 1) for n in (50, 500)
            for a in ("paws", "paws-state", "bc")]
    rows += [dict(row(t, "paws", s, 0.6, variant="stop=train"), pairs=n, data_digest="d")
             for t in TASKS for s in (0, 1) for n in (50, 500)]  # Eq. 3 ahead at both sizes: it is picked
    eq3_state = [dict(row(t, "paws-state", s, 0.4, variant="stop=train"), data_digest="d") for t in TASKS for s in (0, 1)]
    assert standing(rows, args) == {"paws": "stop=train"}
    assert standing(rows + eq3_state[:-1], args) == {"paws": "stop=train"}  # one seed's task still missing
    assert standing(rows + eq3_state, args) == {"paws": "stop=train", "paws-state": "stop=train"}
    table = main_table(rows + eq3_state, TASKS, args.algos, 500, standing(rows + eq3_state, args))
    assert table[2] == "| door-open-v3 | 60 ± 0 | 40 ± 0 | 50 ± 0 | 98 / 52 |"
    assert standing(rows[:-1], args) == {"paws": "default"}  # a pair missing: undecided, the held-out runs
    text = "\n".join(paired_sections(rows + eq3_state, argparse.Namespace(**vars(args), teachers=[])))
    assert "| PAWS-MLP stop=train minus | goal |" in text and "| PAWS-state | +10 | +20.0 ± 0.0 | 2 |" in text
    assert "| PAWS-MLP held-out minus | goal |" in text and "| PAWS-state | +10 | +0.0 ± 0.0 | 2 |" in text


def test_no_whole_seed_gives_no_table():
    rows = [row(t, "paws", 0, 0.5) for t in TASKS]
    assert complete_seeds(rows, TASKS, ALGOS, 500) == []
    assert main_table(rows, TASKS, ALGOS, 500) == []


def test_the_stop_rule_table_pairs_runs_of_one_task_seed_and_dataset():
    from experiments.repro.tables import variant_lines

    rows = [row(t, "paws", s, 0.5) for t in TASKS for s in (0, 1, 2)]
    rows += [row("door-open-v3", "paws", 0, 0.7, variant="stop=train"),
             row("door-open-v3", "paws", 1, 0.4, variant="stop=train"),
             row("drawer-open-v3", "paws", 0, 0.9, variant="stop=train")]
    for r in rows:
        r["data_digest"] = "d"
    rows[-1]["data_digest"] = "another"  # drawer-open's pair is on two datasets: left out
    table = variant_lines(rows, TASKS, "paws", "stop=train", [500])
    # door-open: +20 and -10 points: mean +5, sd 21.2, 2 SE 30; no drawer-open pair, so no all-tasks row
    assert table[2] == "| 500 | door-open-v3 | 55.0 | 50.0 | +5.0 ± 30.0 | 1 of 2 |"
    assert len([line for line in table if line.startswith("| 500")]) == 1
    assert table[-1].endswith("the other in fp32: drawer-open-v3 seed 0 at 500.")


def test_a_task_the_paper_did_not_run_gets_no_paper_numbers():
    tasks = ["door-open-v3", "basketball-v3"]
    rows = [row(t, a, s, 0.5) for t in tasks for a in ALGOS for s in (0, 1)]
    table = main_table(rows, tasks, ALGOS, 500)
    assert table[2].endswith("| 98 / 52 |") and table[3].endswith("| - |")
    assert table[4] == "| mean of the tasks | 50 | 50 |  |"  # no paper mean over tasks it lacks


def stop_rows(leads: dict[int, list[float]]) -> list[dict]:
    """Default runs at 0.5 and stop=train runs `lead` points away, per size, task and seed."""
    rows = []
    for size, per_seed in leads.items():
        for s, lead in enumerate(per_seed):
            for t in TASKS:
                rows += [dict(row(t, "paws", s, 0.5), pairs=size, data_digest="d"),
                         dict(row(t, "paws", s, 0.5 + lead / 100, variant="stop=train"), pairs=size, data_digest="d")]
    return rows


@pytest.mark.parametrize("leads, verdict", [
    ({500: [10, -2], 50: [0, 0]}, "is ahead or level at every size (+4.0 at 500, +0.0 at 50 points"),
    ({500: [10, 2], 50: [-4, -2]}, "ahead at some sizes and behind at others, so the paper's rule is taken (+6.0 at 500, -3.0"),
    ({500: [-10, 2], 50: [-4, -2]}, "the held-out rule is ahead at every size (-4.0 at 500, -3.0 at 50), so it stays"),
])
def test_the_stopping_rule_is_chosen_as_pre_registered(leads, verdict):
    from experiments.repro.pairing import stop_rule_verdict

    rule, text = stop_rule_verdict(stop_rows(leads), TASKS, [0, 1], [500, 50])
    assert verdict in text
    assert text.endswith("so it stays the default.") == ("held-out rule is ahead" in verdict) == (rule == "default")
    assert (rule == "stop=train") == text.endswith("so `stop_on=train` becomes the default.")


def test_the_stopping_rule_waits_for_every_pair_but_not_for_pairs_on_two_datasets():
    from experiments.repro.pairing import stop_rule_verdict

    rows = stop_rows({500: [10, 10], 50: [5, 5]})
    rows = [r for r in rows if not (r["pairs"] == 50 and r["seed"] == 1 and r["task"] == TASKS[0])]
    assert stop_rule_verdict(rows, TASKS, [0, 1], [500, 50]) == (
        None, "The pre-registered stopping rule: not decided yet (3 of 4 pairs at 50 are in).")
    rows.append(dict(row(TASKS[0], "paws", 1, 0.5), pairs=50, data_digest="other"))
    rows.append(dict(row(TASKS[0], "paws", 1, 0.9, variant="stop=train"), pairs=50, data_digest="d"))
    assert "ahead or level at every size (+10.0 at 500, +5.0 at 50" in stop_rule_verdict(rows, TASKS, [0, 1], [500, 50])[1]
    assert "(0 of 4 pairs at 500, 0 of 4 pairs at 50 are in)" in stop_rule_verdict([], TASKS, [0, 1], [500, 50])[1]


def test_the_seed_table_has_every_seed_of_the_default_runs_and_marks_the_missing_ones():
    from experiments.repro.tables import seed_table

    rows = [row(t, a, 0, 0.455) for t in TASKS for a in ALGOS]
    rows += [row("door-open-v3", "paws", 2, 0.8), row("door-open-v3", "paws", 1, 0.1, variant="stop=train")]
    table = seed_table(rows, TASKS, ALGOS, 500)
    assert table[0] == "| task | algorithm | seed 0 | seed 2 |"  # seed 1 has only a variant's run
    assert table[2] == "| door-open-v3 | PAWS-MLP | 45.5 | 80 |"
    assert table[3] == "| door-open-v3 | BC | 45.5 | - |"
    assert len(table) == 2 + len(TASKS) * len(ALGOS)
    assert seed_table(rows, TASKS, ALGOS, 50) == []


def test_the_stops_table_shows_the_advantage_model_each_rule_kept():
    from experiments.repro.tables import stops_table

    kept = {"train/adv_best_step": 75, "train/adv_accuracy_best": 0.8556, "train/adv_val_accuracy_best": 0.88}
    rows = [dict(row("drawer-open-v3", "paws", 4, 0.045), summary={"eval/success_rate/max_smoothed": 0.045, **kept}),
            row("drawer-open-v3", "paws", 4, 0.5, variant="stop=train"),  # its model's numbers not logged
            row("drawer-open-v3", "bc", 4, 0.4), row("drawer-open-v3", "paws", 4, 0.3, variant="neff=0.5"),
            dict(row("door-open-v3", "paws", 0, 0.6), pairs=50)]
    table = stops_table(rows, TASKS)
    assert table[2:] == [
        "| 500 | drawer-open-v3 | 4 | the held-out pairs | 4.5 | 75 | 85.6 | 88 |",
        "| 500 | drawer-open-v3 | 4 | Eq. 3 on the training pairs | 50 | - | - | - |",
        "| 50 | door-open-v3 | 0 | the held-out pairs | 60 | - | - | - |",
    ]
    assert stops_table([r for r in rows if r["algo"] == "bc"], TASKS) == []


def test_the_stopping_rule_is_decided_once_and_later_rows_do_not_reopen_it(tmp_path):
    import argparse

    from experiments.repro.pairing import record_verdict, verdict

    args = argparse.Namespace(tasks=TASKS, algos=["paws", "bc"], pairs=500, few_pairs=50, seeds=[0, 1],
                              stop_on_train=True, out=tmp_path)
    rows = stop_rows({500: [10, 10], 50: [5, 5]})
    record_verdict(rows[:-1], args)  # a pair still missing: nothing is recorded
    assert not (tmp_path / "stop_rule.json").exists() and verdict(rows[:-1], args)[0] is None
    record_verdict(rows, args)
    rule, text = verdict(rows[:4], args)  # a seed's runs moved out to be run again: still decided
    assert rule == "stop=train" and "(4 at 500, 4 at 50); runs added or run again since do not reopen it." in text
    record_verdict([], args)  # never rewritten
    assert verdict([], args) == (rule, text)


def test_the_neff_table_pairs_each_target_with_the_main_runs_by_seed():
    import argparse

    from experiments.repro.page import paired_sections
    from experiments.repro.tables import neff_lines

    main = [dict(row("drawer-open-v3", "paws", s, x, variant="stop=train"), data_digest="d")
            for s, x in ((0, 0.3), (1, 0.5), (2, 0.4))]
    ablation = [dict(row("drawer-open-v3", "paws", s, x, variant=f"stop=train,neff={n:g}"), data_digest=d)
                for n, s, x, d in ((0.3, 0, 0.5, "d"), (0.3, 1, 0.4, "d"), (0.3, 2, 0.9, "other data"),
                                   (0.02, 0, 0.1, "d"))]
    other_task = [dict(row("door-open-v3", "paws", 0, 0.9, variant="stop=train,neff=0.3"), data_digest="d")]
    lines = neff_lines(main + ablation + other_task, "drawer-open-v3", 500, "stop=train")
    assert lines[:2] == ["| target n_eff | success (%) | seeds | minus 0.1 (points, paired by seed) | seeds ahead |",
                         "| ---: | ---: | ---: | ---: | ---: |"]
    # 0.05 has no runs: no line; 0.02 pairs one seed (no spread); 0.3's seed 2 trained on other data
    assert lines[2] == "| 0.02 | 10 | 1 | -20.0 | 0 of 1 |"
    assert lines[3] == "| 0.1 | 40 ± 12 | 3 | - | - |"
    assert lines[4] == "| 0.3 | 60 ± 31 | 3 | +5.0 ± 30.0 | 1 of 2 |"  # +20 and -10 points
    assert lines[5:] == ["", "Left out of the pairing, their two runs trained on different data (a data folder "
                         "made again on another machine) or one computed in bf16 and the other in fp32: n_eff 0.3 seed 2."]
    # a run in bf16 pairs only with runs in bf16, on the same data
    bf16 = [dict(r, summary={**r["summary"], "runtime/bf16": 1.0}) if r["seed"] == 1 and r in ablation else r
            for r in main + ablation]
    assert "n_eff 0.3 seed 1" in neff_lines(bf16, "drawer-open-v3", 500, "stop=train")[-1]
    assert run_data(bf16[4]) == "d+bf16" and run_data(bf16[3]) == run_data({"data_digest": "d"}) == "d"
    assert neff_lines(main, "drawer-open-v3", 500, "default") == []  # no run under that rule
    args = argparse.Namespace(tasks=["drawer-open-v3"], algos=["paws"], pairs=500, few_pairs=50, seeds=[0, 1, 2],
                              stop_on_train=False, ablation_task="drawer-open-v3")
    default_rule = [dict(r, variant=r["variant"].removeprefix("stop=train").removeprefix(",") or "default")
                    for r in main + ablation]
    text = "\n".join(paired_sections(default_rule, args))
    assert "The n_eff ablation (the paper's Fig. 3b" in text and "| 0.3 | 60 ± 31 | 3 | +5.0 ± 30.0 | 1 of 2 |" in text


def test_the_returns_table_is_per_task_and_size_with_the_papers_table_5_beside():
    from experiments.repro.tables import returns_table

    rows = [dict(row("door-open-v3", a, s, 0.5), summary={"eval/return/max_smoothed": 1000.0 + 100 * s})
            for a in ("paws", "bc") for s in (0, 1)]
    rows += [dict(row("door-open-v3", "paws", 0, 0.5), pairs=50, summary={"eval/return/max_smoothed": 700.0})]
    table = returns_table(rows, ["door-open-v3", "drawer-open-v3"], ["paws", "bc"], [500, 50])
    assert table[0] == "| task | preferences | PAWS-MLP | BC | paper PAWS-MLP |"
    # two seeds: mean 1050, 2 SE = 2 * 70.7 / sqrt(2) = 100; one seed: no spread; the paper's (50, 500)
    assert table[2] == "| door-open-v3 | 500 | 1050 ± 100 (2) | 1050 ± 100 (2) | 1819 |"
    assert table[3] == "| door-open-v3 | 50 | 700 (1) | - | 1294 |"
    assert len(table) == 4  # drawer-open has no run
    assert returns_table([], ["door-open-v3"], ["paws"], [500]) == []


def test_the_stops_table_takes_a_run_that_held_nothing_out():
    """At the package's defaults PAWS holds no pairs out: its held-out accuracy is null in
    results.json (a NaN), shown as '-', and its rule is named as it is."""
    row = {"status": "succeeded", "algo": "paws", "variant": "default", "task": "button-press-v3", "seed": 0,
           "pairs": 500, "summary": {"eval/success_rate/max_smoothed": 0.5, "train/adv_best_step": 1200,
                                     "train/adv_accuracy_best": 0.996, "train/adv_val_accuracy_best": None}}
    lines = stops_table([row], ["button-press-v3"], package_defaults=True)
    assert lines[-1] == "| 500 | button-press-v3 | 0 | Eq. 3 on every preference | 50 | 1200 | 99.6 | - |"


def levels(*success: float, episodes: tuple[int, ...] = (250, 250, 250, 250)) -> list[dict]:
    return [{"episodes": n, "success_rate": x} for n, x in zip(episodes, success)]


def test_bc_stands_beside_its_datas_success_and_the_papers():
    from experiments.repro.tables import bc_data_lines

    data = {"door-open-v3": levels(0.0, 0.4, 0.8, 1.0),
            "drawer-open-v3": levels(0.0, 0.5, 1.0, 1.0, episodes=(100, 100, 100, 700)),  # weighted by episodes
            "window-close-v3": levels(0.1, 0.1, 0.1, 0.1)}  # no BC run: no row
    rows = [row("door-open-v3", "bc", 0, 0.1), row("door-open-v3", "bc", 1, 0.3), row("drawer-open-v3", "bc", 0, 0.9),
            row("drawer-open-v3", "paws", 0, 0.0), row("window-close-v3", "paws", 0, 0.0)]
    lines = bc_data_lines(rows, data, 500)
    assert lines[0].startswith("| task | D's success | its best level | BC | seeds | BC minus D's |")
    # door-open: D 55 %, BC 20 ± 20 over 2 seeds; the paper's levels 2 / 41 / 83 / 100 (56.5) and its BC 52
    assert lines[2] == "| door-open-v3 | 55 | 100 | 20 ± 20 | 2 | -35 | 56 / 52 / -4 |"
    # drawer-open: (0 + 50 + 100 + 7 x 100) / 10 = 85 %; the paper's levels average 59.2, its BC 60
    assert lines[3] == "| drawer-open-v3 | 85 | 100 | 90 | 1 | +5 | 59 / 60 / +1 |"
    assert lines[4] == "| mean over the tasks | | | | | -15 | -2 (2 tasks) |"
    assert len(lines) == 5
    assert bc_data_lines([row("door-open-v3", "paws", 0, 0.5)], data, 500) == []  # no BC run at all


def test_the_bc_block_is_written_only_to_a_page_with_a_place_for_it(tmp_path, monkeypatch):
    import argparse

    import experiments.repro.page
    from experiments.repro.page import write
    from trainer.service.sweep import Plan

    monkeypatch.setattr(experiments.repro.page, "data_table", lambda plan, rows, levels: ["(datasets)"])
    monkeypatch.setattr(experiments.repro.page, "dataset_levels",
                        lambda plan, tasks: {t: levels(0.0, 0.4, 0.8, 1.0) for t in tasks})
    a = argparse.Namespace(tasks=TASKS, algos=ALGOS, teachers=[], teacher_seeds=[0], few_label_algos=[], seeds=[0, 1],
                           pairs=500, few_pairs=50, ablation_task="", neff=[], stop_on_train=False,
                           package_defaults=True, out=tmp_path, page=tmp_path / "page.md")
    rows = [{**row(t, al, s, 0.3), "key": f"{t}/{al}/n500/s{s}/default"} for t in TASKS for al in ALGOS for s in (0, 1)]
    a.page.write_text("# Ten tasks\n")
    md = write(rows, a, Plan(tmp_path / "plan.json"), save_rows=False)
    assert "| door-open-v3 | 55 | 100 | 30 ± 0 | 2 | -25 | 56 / 52 / -4 |" in md  # results.md has it always
    assert "repro-bc-data" not in a.page.read_text()
    a.page.write_text("# Ten tasks\n\n<!-- repro-bc-data:begin -->\n<!-- repro-bc-data:end -->\n\nThe rest.\n")
    write(rows, a, Plan(tmp_path / "plan.json"), save_rows=False)
    text = a.page.read_text()
    assert "| drawer-open-v3 | 55 | 100 | 30 ± 0 | 2 | -25 | 59 / 60 / +1 |" in text
    assert "<!-- repro-bc-data:end -->\n\nThe rest.\n" in text  # the rest of the page stays where it was
