"""A benchmark's goal lines: its figure, the raw reference measured in the same run, and the ratio.

Every benchmark ends with `report(...)` for each of its goals. It prints the line and, when
`PAWS_BENCH_RECORD` names a file, appends it there as one JSON object per line, which
`bench/run_all.py` (`make bench`) turns into `bench/out/bench.md`. Also the pieces the result
tables share: `mean_2se`, `data_digest`, which names the data a result row was made on, and
`replace_block`, which writes a benchmark's summary into its place in the README.
"""

from __future__ import annotations

import json
import os
from functools import cache
from pathlib import Path
from typing import Optional

from storage.comparisons import mean_2se as mean_2se  # the one implementation; the comparisons' table uses it too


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


@cache
def data_digest(dataset_id: int) -> str:
    """The content digest (the arrays' sha256) of the current store's dataset, read once a process."""
    from storage import db
    from storage.datasets import content_digest, get_dataset

    with db.session() as s:
        return content_digest(get_dataset(s, dataset_id))


def replace_block(path: Path, name: str, text: str) -> None:
    """Put `text` between the lines `<!-- name:begin -->` and `<!-- name:end -->` of `path` (the
    README's generated tables), leaving the rest of the file as it is."""
    begin, end = f"<!-- {name}:begin -->", f"<!-- {name}:end -->"
    old = path.read_text()
    if old.count(begin) != 1 or old.count(end) != 1 or old.index(begin) > old.index(end):
        raise ValueError(f"{path} needs one line {begin} and, after it, one line {end}")
    head, rest = old.split(begin, 1)
    tail = rest.split(end, 1)[1]
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(f"{head}{begin}\n{text.strip()}\n{end}{tail}")
    os.replace(tmp, path)


def run_command(argv: list[str]) -> str:
    """The command line a result table names: `argv` without the reporting flags (`--report-only`,
    `--readme PATH`), so a table rewritten from its rows names the command that made them."""
    out, skip = [], False
    for a in argv:
        if skip:
            skip = False
        elif a == "--readme":
            skip = True
        elif a != "--report-only" and not a.startswith("--readme="):
            out.append(a)
    return " ".join(out)
