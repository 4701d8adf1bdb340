"""The reproduction's goal table: PAWS's lead over each baseline, paired by seed over the tasks."""

from __future__ import annotations

import pytest

from experiments.repro.tables import NAMES, goal_lines, pair_lines

TASKS = ["door-open-v3", "drawer-open-v3"]


def row(task: str, algo: str, seed: int, success: float, *, pairs: int = 500, variant: str = "default",
        status: str = "succeeded", digest: str | None = None) -> dict:
    return {"task": task, "algo": algo, "seed": seed, "pairs": pairs, "variant": variant, "status": status,
            "summary": {"eval/success_rate/max_smoothed": success}, "data_digest": digest}


def lines_by_algo(rows: list[dict]) -> dict[str, list[str]]:
    """The goal table's rows by algorithm (the command line's name; the table has the paper's)."""
    key = {shown: algo for algo, shown in NAMES.items()}
    table = goal_lines(rows, TASKS, 500)
    rows_end = table.index("") if "" in table else len(table)  # a note on left-out seeds may follow
    return {key[line.split("|")[1].strip()]: [c.strip() for c in line.split("|")[2:-1]] for line in table[2:rows_end]}


def test_the_lead_is_the_per_seed_mean_over_tasks_then_mean_and_2se_over_seeds():
    rows = [row(t, "paws", s, 0.8) for t in TASKS for s in (0, 1)]
    # BC 0.7 on both tasks for seed 0 (lead 10), 0.5 / 0.7 for seed 1 (lead 30 and 10: 20)
    rows += [row(t, "bc", 0, 0.7) for t in TASKS] + [row("door-open-v3", "bc", 1, 0.5),
                                                       row("drawer-open-v3", "bc", 1, 0.7)]
    bc = lines_by_algo(rows)["bc"]
    # leads 10 and 20: mean 15, sd 7.07, 2 SE = 2 * 7.07 / sqrt(2) = 10
    assert bc == ["+20", "+15.0 ± 10.0", "2", "no (interval spans the goal)"]


@pytest.mark.parametrize("other_success, expected", [(0.85, "no (interval below the goal)"),
                                                     (0.3, "yes (interval above the goal)")])
def test_the_verdict_names_where_the_interval_lies(other_success, expected):
    rows = [row(t, "paws", s, 0.8 + 0.01 * s) for t in TASKS for s in (0, 1, 2)]
    rows += [row(t, "paws-state", s, other_success) for t in TASKS for s in (0, 1, 2)]
    assert lines_by_algo(rows)["paws-state"][3] == expected


def test_only_seeds_done_on_every_task_count_and_other_runs_are_left_out():
    rows = [row(t, "paws", s, 0.6) for t in TASKS for s in (0, 1)]
    rows += [row(t, "cpl", 0, 0.5) for t in TASKS]
    rows += [row("door-open-v3", "cpl", 1, 0.1)]  # seed 1 lacks drawer-open: not counted
    rows += [row(t, "cpl", 0, 0.0, variant="stop=train") for t in TASKS]  # a variant, not the main run
    rows += [row(t, "cpl", 0, 0.0, pairs=50) for t in TASKS]  # another size
    rows += [row(t, "cpl", 2, 0.0, status="failed") for t in TASKS] + [row(t, "paws", 2, 0.9) for t in TASKS]
    lines = lines_by_algo(rows)
    assert lines["cpl"] == ["+0", "+10.0", "1", "yes"]
    assert lines["bc"] == ["+20", "-", "0", "-"]


def test_a_seed_whose_two_runs_trained_on_different_data_is_left_out_and_named():
    rows = [row(t, a, s, 0.8 if a == "paws" else 0.5, digest="new") for t in TASKS for a in ("paws", "bc")
            for s in (0, 1)]
    rows[0]["data_digest"] = None  # door-open PAWS seed 0 on an earlier data folder's data (not recorded)
    table = goal_lines(rows, TASKS, 500)
    assert lines_by_algo(rows)["bc"] == ["+20", "+30.0", "1", "yes"]  # seed 1 only
    assert table[-1].endswith("(a data folder made again on another machine) or one computed in bf16 and the other in fp32: "
                              "BC seed 0.")


def test_the_stop_rule_variant_of_paws_is_set_against_the_others_default_runs():
    rows = [row(t, "paws", 0, 0.6) for t in TASKS] + [row(t, "paws", 0, 0.9, variant="stop=train") for t in TASKS]
    rows += [row(t, "bc", 0, 0.5) for t in TASKS] + [row(t, "bc", 0, 0.0, variant="stop=train") for t in TASKS]
    table = goal_lines(rows, TASKS, 500, {"paws": "stop=train"})
    assert table[0].startswith("| PAWS-MLP stop=train minus |")
    assert [c.strip() for c in table[2].split("|")[1:-1]] == ["BC", "+20", "+40.0", "1", "yes"]
    assert lines_by_algo(rows)["bc"][1] == "+10.0"  # the default PAWS runs, unchanged


def test_finished_pairs_outside_whole_seeds_are_set_out_per_task_and_seed_until_the_seeds_are_whole():
    rows = [row(t, "paws", 0, 0.8) for t in TASKS] + [row(t, "bc", 0, 0.6) for t in TASKS]  # seed 0 whole
    rows += [row("door-open-v3", "paws", 1, 0.9), row("door-open-v3", "bc", 1, 0.2)]  # seed 1: one task
    rows += [row("drawer-open-v3", "paws", 1, 0.5), row("drawer-open-v3", "bc", 1, 0.9, digest="other")]
    table = pair_lines(rows, TASKS, 500, algos=["paws", "bc", "cpl"])
    cells = {line.split("|")[1].strip(): [c.strip() for c in line.split("|")[2:-1]] for line in table[2:]}
    # 20, 20 and 70 points; drawer-open's seed 1 trained on two datasets and is not a pair; CPL has none
    assert cells == {"BC": ["3", "2 of 2", "+36.7 ± 33.3", "3 of 3"]}
    rows += [row("drawer-open-v3", "bc", 1, 0.4)]
    rows = [r for r in rows if r.get("data_digest") != "other"]
    assert pair_lines(rows, TASKS, 500, algos=["paws", "bc"]) == []  # seeds 0 and 1 whole: the goal table says it
