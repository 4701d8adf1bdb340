"""A command whose store cannot be reached (PostgreSQL on a port where nothing listens) ends
with one `error:` line that says so, not a traceback."""

from __future__ import annotations

import socket

import pytest
from typer.testing import CliRunner

from cli.main import app


@pytest.mark.faults
def test_a_command_on_an_unreachable_store_says_so(monkeypatch: pytest.MonkeyPatch):
    with socket.socket() as sock:  # a free port, closed again: connections to it are refused
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    monkeypatch.setenv("PAWS_DATABASE_URL", f"postgresql+psycopg://postgres@127.0.0.1:{port}/paws")
    r = CliRunner().invoke(app, ["annotator", "list"])
    lines = r.stderr.strip().splitlines()
    assert r.exit_code == 2 and len(lines) == 1, r.stderr
    assert lines[0].startswith("error: the label store cannot be reached (") and "refused" in lines[0], lines
