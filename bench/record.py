"""A benchmark's goal lines: its figure, the raw reference measured in the same run, and the ratio.

Every benchmark ends with `report(...)` for each of its goals. It prints the line and, when
`PAWS_BENCH_RECORD` names a file, appends it there as one JSON object per line, which
`bench/run_all.py` (`make bench`) turns into `bench/out/bench.md`.
"""

from __future__ import annotations

import json
import os
from typing import Optional


def report(measure: str, figure: float, reference: float, unit: str, reference_name: str,
           goal: Optional[float] = None, command: str = "") -> float:
    """Print `measure: figure / reference = ratio` (and the goal), record it; returns the ratio."""
    ratio = figure / reference if reference else float("nan")
    aim = f" (goal >= {goal:g})" if goal is not None else ""
    print(f"ratio, {measure}: {figure:,.4g} / {reference:,.4g} {unit} ({reference_name}) = {ratio:.2f}{aim}",
          flush=True)
    path = os.environ.get("PAWS_BENCH_RECORD")
    if path:
        with open(path, "a") as f:
            f.write(json.dumps({"measure": measure, "figure": figure, "reference": reference, "unit": unit,
                                "reference_name": reference_name, "ratio": ratio, "goal": goal,
                                "command": command}) + "\n")
    return ratio
