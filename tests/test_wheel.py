"""The wheel as a user gets it: built from the project's files, installed into a fresh virtual
environment (CPU torch first, then the wheel; pip's cache is reused), and run from a folder
outside the checkout: a small dataset from the shipped SAC checkpoints, then `paws serve` with the
label page and the dashboard."""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
import time
import urllib.request
import zipfile
from email.parser import Parser
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SOURCES = ["pyproject.toml", "README.md", "LICENSE", "storage", "trainer", "server", "cli", "web"]
pytestmark = pytest.mark.slow


def _run(cmd: list, **kw) -> subprocess.CompletedProcess:
    r = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, **kw)
    assert r.returncode == 0, f"{cmd}\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
    return r


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Built from a copy of the package's sources, so the build leaves nothing in the checkout."""
    src = tmp_path_factory.mktemp("src")
    for name in SOURCES:
        if (ROOT / name).is_dir():
            shutil.copytree(ROOT / name, src / name, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
        else:
            shutil.copy(ROOT / name, src / name)
    dist = tmp_path_factory.mktemp("dist")
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", dist, src], timeout=600)
    (found,) = dist.glob("paws_studio-*.whl")
    return found


def test_the_wheel_holds_the_pages_the_checkpoints_and_the_migrations(wheel: Path):
    names = set(zipfile.ZipFile(wheel).namelist())
    for page in ("web/label.html", "web/dashboard.html", "web/label.css", "web/favicon.svg", "web/js/api.js"):
        assert page in names
    assert "trainer/behaviour/calibration.json" in names
    tasks = sorted(p.parent.name for p in (ROOT / "trainer/behaviour/checkpoints").glob("*/manifest.json"))
    assert "door-open-v3" in tasks
    for task in tasks:  # every shipped task, every file of it
        for f in (ROOT / "trainer/behaviour/checkpoints" / task).iterdir():
            if f.suffix in (".pt", ".json"):
                assert f"trainer/behaviour/checkpoints/{task}/{f.name}" in names
    assert {"storage/migrations/alembic.ini", "storage/migrations/env.py", "storage/migrations/script.py.mako"} <= names
    versions = {p.name for p in (ROOT / "storage/migrations/versions").glob("*.py")}
    assert versions and all(f"storage/migrations/versions/{v}" in names for v in versions)
    schemas = {p.name for p in (ROOT / "storage/schemas").glob("*.json")}
    assert schemas and all(f"storage/schemas/{s}" in names for s in schemas)
    assert not {n.split("/")[0] for n in names} & {"experiments", "bench", "tests", "devtools", "scripts"}
    (meta_name,) = [n for n in names if n.endswith(".dist-info/METADATA")]
    meta = Parser().parsestr(zipfile.ZipFile(wheel).read(meta_name).decode())
    assert any(n.endswith(".dist-info/licenses/LICENSE") for n in names)
    assert meta["License-Expression"] == "MIT" and meta["Author"] == "PAWS Studio contributors"
    assert meta.get_all("Classifier")
    required = {r.split(">")[0].split("[")[0].split("<")[0].strip().lower() for r in meta.get_all("Requires-Dist")
                if "extra ==" not in r}
    assert {"sqlalchemy", "starlette", "fastapi", "typer", "torch", "numpy"} <= required


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _get(url: str) -> tuple[int, bytes]:
    with urllib.request.urlopen(url, timeout=10) as r:
        return r.status, r.read()


def test_installed_wheel_makes_a_dataset_from_shipped_checkpoints_and_serves(wheel: Path, tmp_path: Path):
    venv = tmp_path / "venv"
    _run([sys.executable, "-m", "venv", venv])
    pip = [venv / "bin/python", "-m", "pip", "install", "-q", "--disable-pip-version-check"]
    _run([*pip, "torch==2.13.0"], timeout=900)
    _run([*pip, wheel], timeout=1800)
    work = tmp_path / "elsewhere"  # outside the checkout: nothing of it on the path
    work.mkdir()
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "PAWS_", "VIRTUAL_ENV"))}
    env |= {"PAWS_DATA_DIR": str(work / "data"), "PAWS_ADMIN_TOKEN": "wheel-test", "PATH": f"{venv / 'bin'}:{env['PATH']}"}
    where = _run([venv / "bin/python", "-c", "import server, trainer, importlib.util as u; "
                  "print(server.__file__); print(u.find_spec('web').submodule_search_locations[0])"],
                 cwd=work, env=env).stdout.split()
    assert all(Path(w).is_relative_to(venv) for w in where), where
    paws = venv / "bin/paws"
    r = _run([paws, "dataset", "create", "--task", "door-open-v3", "--behaviour", "checkpoints",
              "--episodes-per-level", "2", "--segments", "50"], cwd=work, env=env, timeout=900)
    dataset_id = r.stdout.strip().splitlines()[-1]
    show = json.loads(_run([paws, "dataset", "show", dataset_id, "--json"], cwd=work, env=env).stdout)
    meta_text = json.dumps(show)
    assert "paws-studio 0.1.0" in meta_text  # provenance: the package's version, not a git revision
    assert "actor_000067500" in meta_text  # door-open's best shipped level
    port = _free_port()
    server = subprocess.Popen([paws, "serve", "--port", str(port)], cwd=work, env=env,
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        deadline = time.monotonic() + 120
        while True:
            try:
                assert _get(f"http://127.0.0.1:{port}/api/health")[0] == 200
                break
            except OSError:
                assert server.poll() is None and time.monotonic() < deadline, server.stdout.read() if server.stdout else ""
                time.sleep(0.5)
        status, body = _get(f"http://127.0.0.1:{port}/label")
        assert status == 200 and b"<html" in body.lower()
        status, body = _get(f"http://127.0.0.1:{port}/dashboard")
        assert status == 200 and b"<html" in body.lower()
        assert _get(f"http://127.0.0.1:{port}/static/js/api.js")[0] == 200
    finally:
        server.terminate()
        server.wait(timeout=30)
