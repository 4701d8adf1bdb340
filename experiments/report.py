"""The pieces the experiments' result tables share: `mean_2se`, `signed` (a lead as the tables
print it), `data_digest`, which names the data a result row was made on, `run_command`, the
command a table names, and `write_block`, which writes an experiment's summary between its
markers in a documentation page.
"""

from __future__ import annotations

import os
from functools import cache
from pathlib import Path

from storage.comparisons import mean_2se as mean_2se  # the one implementation; the comparisons' table uses it too


def signed(x: float, digits: int = 1) -> str:
    """A difference with its sign, to `digits` decimals. One that would round to zero gets up to
    three more, so that its sign means something (-0.4 at 0 decimals is "-0.4", never "-0"); one
    still zero after them is "+0"."""
    d = digits
    while round(x, d) == 0 and x != 0 and d < digits + 3:
        d += 1
    if round(x, d) == 0:
        return f"{0.0:+.{digits}f}"
    return f"{x:+.{d}f}"


@cache
def data_digest(dataset_id: int) -> str:
    """The content digest (the arrays' sha256) of the current store's dataset, read once a process."""
    from storage import db
    from storage.datasets import content_digest, get_dataset

    with db.session() as s:
        return content_digest(get_dataset(s, dataset_id))


def write_block(page: Path, name: str, text: str) -> None:
    """Put `text` between the lines `<!-- name:begin -->` and `<!-- name:end -->` of the page,
    leaving the rest of it as it is; a page without them gets them, with `text`, at its end.
    The page must exist, and markers it has must be one of each, begin first."""
    begin, end = f"<!-- {name}:begin -->", f"<!-- {name}:end -->"
    if not page.is_file():
        raise FileNotFoundError(f"{page}: no such page (the block {name!r} goes into an existing page)")
    old = page.read_text()
    if begin not in old and end not in old:
        head, tail = old.rstrip("\n") + ("\n\n" if old.strip() else ""), "\n"
    elif old.count(begin) != 1 or old.count(end) != 1 or old.index(begin) > old.index(end):
        raise ValueError(f"{page} needs one line {begin} and, after it, one line {end}")
    else:
        head, rest = old.split(begin, 1)
        tail = rest.split(end, 1)[1]
    tmp = page.with_name(page.name + ".tmp")
    tmp.write_text(f"{head}{begin}\n{text.strip()}\n{end}{tail}")
    os.replace(tmp, page)


def has_block(page: Path, name: str) -> bool:
    """Whether the page holds the block's first line `<!-- name:begin -->`: a block that only some
    pages show is written only where the page has a place for it."""
    return page.is_file() and f"<!-- {name}:begin -->" in page.read_text()


def run_command(module: str, args: list[str]) -> str:
    """The command line a result table names: `python -m module` and `args` without the reporting
    flags (`--report-only`, `--page PATH`), so a table rewritten from its rows names the command
    that made them."""
    out, skip = [f"python -m {module}"], False
    for a in args:
        if skip:
            skip = False
        elif a == "--page":
            skip = True
        elif a != "--report-only" and not a.startswith("--page="):
            out.append(a)
    return " ".join(out)
