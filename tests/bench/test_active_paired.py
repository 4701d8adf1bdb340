"""The active evaluation's paired table: each scheme minus uniform sampling, seed by seed."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))

from bench_active import paired_lines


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
