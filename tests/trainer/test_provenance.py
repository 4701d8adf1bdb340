"""The code revision recorded on datasets and runs: git in this project's checkout, the installed
package's version elsewhere."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

from trainer import provenance

ROOT = Path(__file__).resolve().parents[2]


def test_in_this_checkout_it_is_the_head_commit():
    assert provenance.is_own_checkout(ROOT)
    head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True).stdout.strip()
    rev = provenance.checkout_revision(ROOT)
    assert re.fullmatch(r"[0-9a-f]{40}(-dirty)?", rev) and rev.startswith(head)


def test_a_folder_that_is_not_this_projects_checkout_is_not_asked_git(tmp_path):
    other = tmp_path / "other-repo"  # some other repository, as a venv's site-packages may sit in
    other.mkdir()
    subprocess.run(["git", "init", "-q", str(other)], check=True)
    (other / "pyproject.toml").write_text('[project]\nname = "something-else"\n')
    assert not provenance.is_own_checkout(other)
    assert not provenance.is_own_checkout(tmp_path)  # no .git, no pyproject.toml: site-packages
    copy = tmp_path / "copy"  # this project's files without git
    copy.mkdir()
    shutil.copy(ROOT / "pyproject.toml", copy / "pyproject.toml")
    assert not provenance.is_own_checkout(copy)
    assert re.fullmatch(r"paws-studio (\d+\.\d+\.\d+.*|unknown)", provenance.package_version())
