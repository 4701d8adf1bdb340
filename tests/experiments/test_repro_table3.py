"""Table 3's four cells (segment or state weights, MLP or transformer advantage model): per task
beside the paper's Table 7, the mean over whole seeds beside Table 3, the contrasts paired."""

from __future__ import annotations

from experiments.repro.paper import PAPER_TABLE3, PAPER_TABLE67, TABLE3_CELLS
from experiments.repro.tables import table3_lines

TASKS = ["door-open-v3", "drawer-open-v3"]
SUCCESS = {"paws": 0.8, "paws-transformer": 0.7, "paws-state": 0.6, "paws-state-transformer": 0.3}


def row(task: str, algo: str, seed: int, success: float, digest: str = "d", pairs: int = 500) -> dict:
    return {"task": task, "algo": algo, "seed": seed, "pairs": pairs, "variant": "default",
            "status": "succeeded", "summary": {"eval/success_rate/max_smoothed": success}, "data_digest": digest}


def cells(line: str) -> list[str]:
    return [c.strip() for c in line.split("|")[1:-1]]


def test_the_paper_s_table3_is_the_mean_of_its_tables_6_and_7():
    for col in (0, 1):
        for a in TABLE3_CELLS:
            assert abs(sum(PAPER_TABLE67[t][a][col] for t in PAPER_TABLE67) / 10 - PAPER_TABLE3[a][col]) < 0.51


def test_cells_per_task_the_mean_over_whole_seeds_and_the_contrasts_paired_by_task_and_seed():
    rows = [row(t, a, s, x + 0.1 * s) for t in TASKS for a, x in SUCCESS.items() for s in (0, 1)]
    rows += [row("door-open-v3", "paws", 2, 1.0)]  # seed 2 has one cell on one task: not whole
    lines = table3_lines(rows, TASKS, 500)
    assert lines[0].startswith("| task | PAWS-MLP | PAWS-Transformer | PAWS-state | PAWS-state-Transformer | paper")
    door = cells(lines[2])
    assert door[0] == "door-open-v3" and door[1] == "90 ± 12 (3)" and door[4] == "35 ± 10 (2)"
    assert door[5] == "98 / 96 / 82 / 64"  # the paper's Table 7
    mean = cells(lines[4])
    assert mean == ["mean of the tasks, seeds 0-1", "85", "75", "65", "35", "78 / 78 / 67 / 63 (ten tasks)"]
    contrasts = {c[0]: c[1:] for c in map(cells, lines[7:])}
    # seed 2's PAWS run has no state twin: 4 pairs, each 20 points (0.8 - 0.6 at every seed)
    assert contrasts["segment minus state, MLP"] == ["4", "+20.0 ± 0.0", "4 of 4", "+16.0"]
    assert contrasts["segment minus state, transformer"] == ["4", "+40.0 ± 0.0", "4 of 4", "+20.0"]
    assert contrasts["MLP minus transformer, state"] == ["4", "+30.0 ± 0.0", "4 of 4", "+5.5"]


def test_runs_on_other_data_are_not_paired_and_without_a_cell_s_run_there_is_no_table():
    rows = [row(t, a, 0, x) for t in TASKS for a, x in SUCCESS.items()]
    rows[2]["data_digest"] = "another"  # door-open PAWS-state on other data
    contrasts = {c[0]: c[1:] for c in map(cells, table3_lines(rows, TASKS, 500)[6:])}
    assert contrasts["segment minus state, MLP"][:2] == ["1", "+20.0"]
    assert table3_lines([row(t, "bc", 0, 0.5) for t in TASKS], TASKS, 500) == []
    at_50 = table3_lines([row(t, a, 0, x, pairs=50) for t in TASKS for a, x in SUCCESS.items()], TASKS, 50)
    assert cells(at_50[2])[5] == "65 / 70 / 40 / 42"  # the paper's Table 6


def test_the_section_is_in_a_view_that_runs_all_four_cells_at_each_size_with_runs():
    import argparse

    from experiments.repro.page import table3_section

    rows = [row(t, a, 0, x) for t in TASKS for a, x in SUCCESS.items()]
    args = argparse.Namespace(algos=["paws", "bc", *TABLE3_CELLS[1:]], tasks=TASKS, pairs=500, few_pairs=50)
    section = table3_section(rows, args)
    assert section[1].startswith("Segment against state weights") and "at 500 preferences (the paper's Table 3 " \
        "over the tasks, Table 7 per task" in section[1]
    assert not any("at 50 preferences" in line for line in section)  # no run at 50
    assert table3_section(rows, argparse.Namespace(**{**vars(args), "algos": ["paws", "paws-state", "bc"]})) == []
