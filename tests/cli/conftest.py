"""`paws` in this process (`typer.testing.CliRunner`), with the same error handling as the installed
command (`cli.common.PawsGroup`); `tests/cli/test_cli.py` keeps the end-to-end subprocess runs."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import pytest
from typer.testing import CliRunner

from cli.main import app


@dataclass
class Ran:
    returncode: int
    stdout: str
    stderr: str

    def error(self) -> str:
        """The one `error: ...` line of a refused command (exit status 2, nothing else on stderr)."""
        lines = self.stderr.strip().splitlines()
        assert self.returncode == 2, (self.returncode, self.stdout, self.stderr)
        assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in self.stderr, self.stderr
        return lines[0]


Paws = Callable[..., Ran]


@pytest.fixture
def paws() -> Paws:
    """Run `paws ARGS` in process: `paws(*args, env_dir=None, check=True)`; `env_dir` is the data
    folder (default: the test's PAWS_DATA_DIR)."""

    def run(*args: str, env_dir: Optional[Path] = None, check: bool = True) -> Ran:
        env = None if env_dir is None else {"PAWS_DATA_DIR": str(env_dir)}
        r = CliRunner().invoke(app, list(args), env=env)
        if r.exception is not None and not isinstance(r.exception, SystemExit):
            raise r.exception  # a bug, not a user error: show its traceback
        ran = Ran(r.exit_code, r.stdout, r.stderr)
        if check and ran.returncode != 0:
            raise AssertionError(f"paws {args} failed ({ran.returncode}): {ran.stderr[-2000:]}")
        return ran

    return run
