"""The docs site builds with `mkdocs build --strict` (a broken link, a missing page, an unknown
Python object in the reference fail it), the results pages keep the blocks `make report` writes,
and the README stays a front door."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.slow
def test_the_site_builds_strict(tmp_path: Path):
    import mkdocs  # noqa: F401  (the `docs` and `test` extras install it: missing, this fails, never skips)

    r = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(tmp_path / "site")],
                       cwd=ROOT, capture_output=True, text=True, timeout=600,
                       env={**os.environ, "NO_MKDOCS_2_WARNING": "1"})
    assert r.returncode == 0, r.stderr[-4000:]
    site = tmp_path / "site"
    for page in ("getting-started", "concepts", "labelling", "training", "data-formats", "api", "deployment",
                 "development", "reference", "results/reproduction", "results/active-selection",
                 "results/behaviour-levels", "results/performance"):
        assert (site / page / "index.html").is_file(), page
    reference = (site / "reference/index.html").read_text()
    for name in ("load_export", "lambda_for_target_neff", "target_neff"):  # mkdocstrings read the code
        assert name in reference
    assert (site / "bench/out/screenshots/label-desktop.png").is_file()  # pictures served from where they are made


@pytest.mark.parametrize("page, block", [("docs/results/reproduction.md", "repro-results"),
                                         ("docs/results/active-selection.md", "active-results")])
def test_results_pages_hold_one_generated_block_each(page: str, block: str):
    text = (ROOT / page).read_text()
    begin, end = f"<!-- {block}:begin -->", f"<!-- {block}:end -->"
    assert text.count(begin) == 1 and text.count(end) == 1 and text.index(begin) < text.index(end)


def test_the_readme_is_a_front_door():
    text = (ROOT / "README.md").read_text()
    assert len(text.splitlines()) <= 150
    for needed in ("make demo", "make test", "bench/out/screenshots/label-desktop.png", "LICENSE",
                   "Preference Learning with Advantage-weighted Segments"):
        assert needed in text, needed
    for link in re.findall(r"\]\((docs/[^)#]+)", text):  # every link into the docs names a page that exists
        assert (ROOT / link).is_file(), link
