"""Where an artefact came from: the code revision recorded on datasets and runs.

Run from this project's own git checkout (a plain or editable install of it), that is the
checkout's HEAD commit, with `-dirty` while tracked files have uncommitted changes. Run from an
installed wheel, it is the installed distribution and its version (`paws-studio 0.1.0`): git is
not asked then, so a virtual environment that sits inside some other repository does not record
that repository's commit."""

from __future__ import annotations

import subprocess
import tomllib
from functools import lru_cache
from pathlib import Path

from storage.export import DISTRIBUTION, package_version  # the installed version, as exports record it

ROOT = Path(__file__).resolve().parent.parent  # the checkout's root, or site-packages when installed


def is_own_checkout(root: Path = ROOT) -> bool:
    """`root` is this project's source tree under git: a `.git` beside a pyproject.toml that names
    this distribution (site-packages has neither)."""
    try:
        project = tomllib.loads((root / "pyproject.toml").read_text()).get("project", {})
    except (OSError, tomllib.TOMLDecodeError):
        return False
    return (root / ".git").exists() and project.get("name") == DISTRIBUTION


def checkout_revision(root: Path = ROOT) -> str:
    """The checkout's HEAD commit, with `-dirty` when tracked files have uncommitted changes;
    "unknown" when git cannot tell."""
    try:
        rev = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True,
                             text=True, timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root,
                               capture_output=True, text=True, timeout=10).stdout.strip()
        return rev + ("-dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


@lru_cache(maxsize=1)
def git_revision() -> str:
    """The code revision: the checkout's commit in this project's checkout, else the installed
    package's version (module docstring)."""
    return checkout_revision() if is_own_checkout() else package_version()
