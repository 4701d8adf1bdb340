"""The active evaluation's paired table: each scheme minus uniform sampling, seed by seed."""

from __future__ import annotations

from experiments.active.run import page_summary, paired_lines


def row(scheme: str, size: int, seed: int, accuracy: float, spearman: float, success: float | None = None,
        digest: str | None = None) -> dict:
    r = {"task": "door-open-v3", "preferences": size, "scheme": scheme, "seed": seed, "accuracy": accuracy,
         "spearman": spearman, "labels_digest": digest or f"{scheme}-{size}-{seed}"}
    if success is not None:
        r.update(policy_status="succeeded", success=success)
    return r


def test_differences_are_paired_by_seed_and_round_one_is_left_out():
    rows = [row(s, 50, seed, 0.7, 0.6, digest=f"round1-{seed}") for s in ("uniform", "disagreement")
            for seed in (0, 1)]
    rows += [row("uniform", 100, 0, 0.70, 0.60, success=0.5), row("disagreement", 100, 0, 0.72, 0.65, success=0.4),
             row("uniform", 100, 1, 0.80, 0.70), row("disagreement", 100, 1, 0.84, 0.68, success=0.9)]
    table = paired_lines(rows)
    assert len(table) == 3  # header, rule and the 100-preference row: the shared round 1 is not compared
    cells = [c.strip() for c in table[2].split("|")[1:-1]]
    # accuracy +2 and +4 points: mean 3, sd 1.414, 2 SE 2; Spearman +0.05 and -0.02
    assert cells == ["door-open-v3", "100", "disagreement", "+3.0 ± 2.0 (2 of 2 ahead)",
                     "+0.015 ± 0.070 (1 of 2 ahead)", "-10 (0 of 1 ahead)"]  # success: seed 0 only


def test_round_one_stays_out_while_a_later_seed_has_no_labels_digest_yet():
    rows = [row(s, 50, 0, 0.7, 0.6, digest="round1-0") for s in ("uniform", "disagreement")]
    rows += [row("uniform", 50, 1, 0.7, 0.6, digest="round1-1"), row("disagreement", 50, 1, 0.7, 0.6)]
    del rows[-1]["labels_digest"]  # its seed's turn has not come: the digest is not written yet
    assert len(paired_lines(rows)) == 2  # header and rule only


def test_the_page_summary_puts_the_schemes_side_by_side():
    rows = [row("uniform", 100, seed, 0.70 + 0.02 * seed, 0.6, success=0.5) for seed in (0, 1)]
    rows += [row("disagreement", 100, 0, 0.75, 0.7)]
    text = page_summary(rows)
    assert "| task | preferences | uniform | disagreement | PAWS, uniform | PAWS, disagreement |" in text
    # uniform: 70 and 72 % (mean 71, 2 SE 2), success 50 on both seeds; disagreement one seed, no PAWS run
    assert "| door-open-v3 | 100 | 71.0 ± 2.0 / 0.600 ± 0.000 | 75.0 / 0.700 | 50 ± 0 (2) | - |" in text
    assert "| door-open-v3 | 100 | disagreement | +5.0 (1 of 1 ahead) | +0.100 (1 of 1 ahead) | - |" in text


def test_its_paws_runs_name_the_stopping_rule_they_were_measured_with():
    from experiments.active.run import HELD_OUT, run_spec

    spec = run_spec(1, [2, 3], 0, "oracle:expert")
    assert spec["options"]["stop_on"] == "heldout" and spec["options"]["adv_max_steps"] == HELD_OUT["adv_max_steps"]
    assert run_spec(1, [2], 0, "oracle:expert", {"stop_on": "train"})["options"]["stop_on"] == "train"
