"""scripts/behaviour-levels.sh, the queue of SAC runs: which tasks it starts, with which budget, and
which it skips. `PAWS` is a stand-in that records its arguments and says it shipped (or not), since
the real command trains for hours and ships into this checkout."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SCRIPT = ROOT / "scripts" / "behaviour-levels.sh"
STAND_IN = """#!/usr/bin/env bash
echo "$*" >> "$CALLS"
case " $* " in *" --task $NO_SHIP "*) echo "no behaviour levels yet" >&2 ;; *) echo "shipped to x" ;; esac
"""


@pytest.fixture
def queue(tmp_path):
    paws = tmp_path / "paws"
    paws.write_text(STAND_IN)
    paws.chmod(0o755)
    sac = tmp_path / "sac"
    calls = tmp_path / "calls"

    def run(*tasks: str, no_ship: str = "none") -> list[str]:
        calls.unlink(missing_ok=True)
        env = {**os.environ, "SAC_DIR": str(sac), "WORKERS": "1", "PAWS": str(paws), "CALLS": str(calls),
               "NO_SHIP": no_ship, "SNAPSHOT_DIR": str(tmp_path / "snapshots")}
        subprocess.run(["bash", str(SCRIPT), *tasks], env=env, check=True, capture_output=True, timeout=60)
        return calls.read_text().splitlines() if calls.exists() else []

    return run, sac


def test_each_task_runs_once_at_its_budget_and_is_skipped_once_shipped(queue):
    run, sac = queue
    calls = run("door-open-v3", "Hopper-v5")
    assert [c.split(" --out ")[0] for c in calls] == ["behaviour train --task door-open-v3 --steps 400000",
                                                      "behaviour train --task Hopper-v5 --steps 500000"]
    assert all(c.endswith("--passed-after 50000 --ship --nearest-at-budget") for c in calls)
    assert (sac / "Hopper-v5.shipped").read_text().split()[1] == "500000"
    assert run("door-open-v3", "Hopper-v5") == []


def test_a_larger_budget_trains_a_shipped_task_on(queue):
    run, sac = queue
    run("Walker2d-v5")
    assert run("Walker2d-v5:500000") == []  # shipped at that budget already
    [call] = run("Walker2d-v5:1000000")
    assert "--task Walker2d-v5 --steps 1000000 --out " + str(sac / "Walker2d-v5-s0") in call
    assert (sac / "Walker2d-v5.shipped").read_text().split()[1] == "1000000"
    (sac / "Walker2d-v5.shipped").write_text("2026-01-01T00:00:00Z\n")  # a marker that names no budget
    assert run("Walker2d-v5") == [] and len(run("Walker2d-v5:1000000")) == 1


def test_a_run_that_ships_nothing_leaves_no_marker_and_runs_again(queue):
    run, sac = queue
    (sac).mkdir()
    (sac / "lever-pull-v3.log").write_text("shipped to an earlier selection\n")  # an earlier run's line
    assert len(run("lever-pull-v3", no_ship="lever-pull-v3")) == 1
    assert not (sac / "lever-pull-v3.shipped").exists()
    assert len(run("lever-pull-v3", no_ship="lever-pull-v3")) == 1


def test_a_task_without_saved_state_starts_from_its_snapshot_and_a_saved_state_is_kept(queue, tmp_path):
    run, sac = queue
    snap = tmp_path / "snapshots" / "Walker2d-v5-s0"
    (snap / "state").mkdir(parents=True)
    (snap / "state" / "progress.json").write_text('{"step": 5}')
    run("Walker2d-v5:1000000")
    assert (sac / "Walker2d-v5-s0" / "state" / "progress.json").read_text() == '{"step": 5}'
    assert "starts from the snapshot" in (sac / "Walker2d-v5.log").read_text()
    (sac / "Walker2d-v5-s0" / "state" / "progress.json").write_text('{"step": 9}')  # trained on here
    (sac / "Walker2d-v5.shipped").unlink()
    run("Walker2d-v5:1000000")
    assert (sac / "Walker2d-v5-s0" / "state" / "progress.json").read_text() == '{"step": 9}'
    assert (sac / "Walker2d-v5.log").read_text().count("starts from the snapshot") == 1
