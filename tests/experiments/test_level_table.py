"""The data's Table 8 from the shipped manifests."""

import json

from experiments.level_table import rows, table


def _manifest(task, levels, **extra):
    return {"task": task, "levels": [{"level": i, **lvl} for i, lvl in enumerate(levels)], **extra}


def test_rows_give_each_level_and_mark_the_ones_outside_their_band(tmp_path):
    (tmp_path / "plate-slide-v3").mkdir()
    levels = [{"step": s, "success_rate": p, "mean_return": r} for s, p, r in
              [(10000, 0.1, 300.0), (20000, 0.62, 800.0), (25000, 0.75, 1100.0), (40000, 0.95, 1900.0)]]
    (tmp_path / "plate-slide-v3" / "manifest.json").write_text(json.dumps(_manifest(
        "plate-slide-v3", levels, exceptions=[{"level": 1, "why": "none in band"}],
        trained={"steps": 40000, "wall_s": 1500.0})))
    (tmp_path / "Hopper-v5").mkdir()
    loco = [{"step": s, "success_rate": 0.0, "mean_return": r, "return_share": r / 800} for s, r in
            [(5000, 80.0), (20000, 320.0), (40000, 560.0), (90000, 800.0)]]
    (tmp_path / "Hopper-v5" / "manifest.json").write_text(json.dumps(_manifest("Hopper-v5", loco)))
    out = rows(tmp_path)
    plate = next(r for r in out if r.startswith("| plate-slide-v3 |"))
    assert plate == ("| plate-slide-v3 | 10k / 10.0 % / 300 | 20k / 62.0 %* / 800 | 25k / 75.0 % / 1100 | "
                     "40k / 95.0 % / 1900 | 25 min, 40k steps |")
    assert out[out.index(plate) + 1].startswith("| paper | 50k / 9.21 % / 487 |")
    hopper = next(r for r in out if r.startswith("| Hopper-v5 |"))
    assert "90k / 100 % of best / 800" in hopper and hopper.endswith("| not recorded |")
    assert "| door-open-v3 | no shipped levels yet | | | | |" in out
    assert len([r for r in out if r.startswith("| paper (Table 2) |")]) == 3
    assert table(tmp_path).startswith("| task | L0 |")
