"""A benchmark's scratch folder: a new temporary folder, removed afterwards unless PAWS_FAULTS_KEEP
is set (then its path is printed on stderr, to look at what the run left). It imports none of the
project's packages."""

from __future__ import annotations

import os
import shutil
import sys
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


@contextmanager
def scratch(prefix: str) -> Iterator[Path]:
    work = Path(tempfile.mkdtemp(prefix=prefix))
    try:
        yield work
    finally:
        if os.environ.get("PAWS_FAULTS_KEEP"):
            print(f"kept {work}", file=sys.stderr)
        else:
            shutil.rmtree(work, ignore_errors=True)
