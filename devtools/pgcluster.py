"""A throwaway PostgreSQL cluster for the tests and the benchmarks: `initdb` in a temporary
folder, a server on a free loopback port, removed on exit.

PostgreSQL refuses to run as root, so as root the binaries run as the `postgres` OS user (made by
Debian's `postgresql` package, which scripts/setup.sh installs); anyone else runs them as
themselves. The binaries are Debian's, under /usr/lib/postgresql/<version>/bin (or PAWS_PG_BIN).
"""

from __future__ import annotations

import glob
import itertools
import os
import shutil
import socket
import subprocess
import tempfile
import time
from pathlib import Path
from typing import Optional

import psycopg


class NoPostgres(RuntimeError):
    """No PostgreSQL binaries here."""


def pg_bin() -> Path:
    """The folder with initdb and pg_ctl (the newest version installed), or NoPostgres."""
    given = os.environ.get("PAWS_PG_BIN")
    found = [given] if given else sorted(glob.glob("/usr/lib/postgresql/*/bin"),
                                          key=lambda p: int(Path(p).parent.name) if Path(p).parent.name.isdigit() else 0)
    for folder in reversed(found):
        if (Path(folder) / "initdb").is_file() and (Path(folder) / "pg_ctl").is_file():
            return Path(folder)
    raise NoPostgres("no PostgreSQL binaries (initdb, pg_ctl) under /usr/lib/postgresql/*/bin or PAWS_PG_BIN: "
                     "install Debian's postgresql package (scripts/setup.sh does, as root)")


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


class Cluster:
    """A PostgreSQL server of its own: `url(name)` is a database's SQLAlchemy URL."""

    def __init__(self, *, durable: bool = False, max_connections: int = 300) -> None:
        """`durable`: fsync and synchronous commits on, as in production (the benchmark's
        setting); off by default, which a throwaway test cluster does not need."""
        self.bin = pg_bin()
        self.as_root = os.geteuid() == 0
        self.root = Path(tempfile.mkdtemp(prefix="paws-pg-"))
        self.data = self.root / "data"
        self.port = _free_port()
        self.durable = durable
        self.max_connections = max_connections
        self._names = itertools.count()
        if self.as_root:
            shutil.chown(self.root, "postgres", "postgres")

    def _run(self, *args: str) -> subprocess.CompletedProcess:
        cmd = [str(self.bin / args[0]), *args[1:]]
        if self.as_root:
            cmd = ["runuser", "-u", "postgres", "--", *cmd]
        return subprocess.run(cmd, check=True, capture_output=True, text=True, cwd=self.root)

    def start(self) -> Cluster:
        self._run("initdb", "-D", str(self.data), "-U", "postgres", "-A", "trust", "-E", "UTF8",
                  "--locale=C", "--no-sync")
        self.start_again()
        return self

    def start_again(self) -> None:
        """Start the server (after `crash`) with the options `start` gave it, once it accepts connections."""
        opts = [f"-p {self.port}", "-c listen_addresses=127.0.0.1", f"-k {self.root}",
                f"-c max_connections={self.max_connections}", "-c shared_buffers=64MB"]
        if not self.durable:
            opts += ["-c fsync=off", "-c synchronous_commit=off", "-c full_page_writes=off"]
        self._run("pg_ctl", "-D", str(self.data), "-l", str(self.root / "server.log"), "-o", " ".join(opts),
                  "-w", "-t", "60", "start")

    def crash(self) -> None:
        """`pg_ctl stop -m immediate`: every backend killed at once, no checkpoint; the next start
        recovers from the WAL."""
        self._run("pg_ctl", "-D", str(self.data), "-m", "immediate", "-w", "stop")

    def stop(self) -> None:
        try:
            self._run("pg_ctl", "-D", str(self.data), "-m", "immediate", "-w", "stop")
        except subprocess.CalledProcessError:
            pass
        finally:
            shutil.rmtree(self.root, ignore_errors=True)

    def __enter__(self) -> Cluster:
        return self.start()

    def __exit__(self, *_exc: object) -> None:
        self.stop()

    def url(self, name: str = "postgres") -> str:
        return f"postgresql+psycopg://postgres@127.0.0.1:{self.port}/{name}"

    def _admin(self, sql: str) -> None:
        with psycopg.connect(f"host=127.0.0.1 port={self.port} user=postgres dbname=postgres", autocommit=True) as c:
            c.execute(sql)

    def create_database(self, name: Optional[str] = None, template: Optional[str] = None) -> str:
        """A new empty database (or a copy of `template`, which nobody may be connected to);
        returns its name."""
        name = name or f"paws_{os.getpid()}_{next(self._names)}"
        copy = f" TEMPLATE {template} STRATEGY FILE_COPY" if template else ""
        self._admin(f"CREATE DATABASE {name}{copy}")
        return name

    def drop_database(self, name: str) -> None:
        self._admin(f"DROP DATABASE IF EXISTS {name} WITH (FORCE)")


def wait_for(url: str, timeout: float = 30.0) -> None:
    """Until the database at `url` (SQLAlchemy form) accepts connections."""
    dsn = url.replace("postgresql+psycopg://", "postgresql://")
    deadline = time.monotonic() + timeout
    while True:
        try:
            psycopg.connect(dsn).close()
            return
        except psycopg.OperationalError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)
