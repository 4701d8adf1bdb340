"""The storage and server packages need neither the simulator nor torch: every module of theirs
imports in a process where MuJoCo, MetaWorld, gymnasium and torch cannot be imported (the tests'
sim-free mode, PAWS_TEST_NO_SIM=1: tests/fixtures/no_sim), and loads none of them."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
NO_SIM = ROOT / "tests" / "fixtures" / "no_sim"

IMPORT_ALL = """
import importlib, pkgutil, sys
import server, storage

for pkg in (storage, server):
    for m in pkgutil.walk_packages(pkg.__path__, pkg.__name__ + "."):
        if ".migrations." not in m.name + ".":
            importlib.import_module(m.name)
print(sorted(k for k in sys.modules if k.partition(".")[0] in ("mujoco", "metaworld", "gymnasium", "torch")))
"""


def _blocked(code: str) -> subprocess.CompletedProcess:
    pythonpath = os.pathsep.join(filter(None, [str(NO_SIM), str(ROOT), os.environ.get("PYTHONPATH")]))
    return subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120,
                          env=dict(os.environ, PYTHONPATH=pythonpath))


def test_the_blocker_makes_the_simulator_and_torch_unimportable():
    names = ["torch", "mujoco", "metaworld", "gymnasium", "torch.nn", "gymnasium.envs.mujoco", "numpy", "fastapi"]
    p = _blocked(f"""
import importlib
for name in {names!r}:
    try:
        importlib.import_module(name)
        print(name, "imported")
    except ModuleNotFoundError as e:
        print(name, "blocked" if "PAWS_TEST_NO_SIM=1" in str(e) else e)
""")
    assert p.returncode == 0, p.stderr
    assert p.stdout.splitlines() == [f"{n} blocked" for n in names[:6]] + ["numpy imported", "fastapi imported"]


def test_every_storage_and_server_module_imports_without_them():
    p = _blocked(IMPORT_ALL)
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip().splitlines()[-1] == "[]"
