"""The import graph of every top-level package (imports inside functions included): data flows one
way, `web -> server -> storage <- trainer`, the command line (`cli`) is the one package that imports
both the server and the trainer, and no module takes part in a circle."""

from __future__ import annotations

import ast
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
# every top-level folder of Python code; a new one must be added here (test_every_package_is_checked)
PACKAGES = ("storage", "server", "trainer", "cli", "bench", "experiments", "devtools", "tests")
# (importer, imported): arrows that must never be
FORBIDDEN = [
    ("storage", "server"), ("storage", "trainer"), ("storage", "cli"),
    ("server", "trainer"), ("server", "cli"),
    ("trainer", "server"), ("trainer", "cli"),
    ("bench", "tests"), ("bench", "cli"), ("experiments", "tests"), ("experiments", "cli"),
    ("devtools", "storage"), ("devtools", "server"), ("devtools", "trainer"), ("devtools", "cli"), ("devtools", "tests"),
]


def module_name(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imports_of(path: Path, root: Path, known: set[str]) -> set[str]:
    """The project modules `path` imports anywhere in its body (resolved to known module names)."""
    me = module_name(path, root)
    package = me if path.name == "__init__.py" else me.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                base = ".".join([*anchor, base] if base else anchor)
            # `from pkg import mod` names a module when pkg.mod is one, else a name in pkg.
            targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in known else base for a in node.names]
        else:
            continue
        for t in targets:
            while t and t not in known:
                t = t.rpartition(".")[0]
            if t and t != me:
                found.add(t)
    return found


def graph(root: Path = ROOT) -> dict[str, set[str]]:
    files = [f for pkg in PACKAGES if (root / pkg).is_dir() for f in sorted((root / pkg).rglob("*.py"))]
    known = {module_name(f, root) for f in files}
    return {module_name(f, root): imports_of(f, root, known) for f in files}


def cycles(g: dict[str, set[str]]) -> list[list[str]]:
    """Every strongly connected component with more than one module (Tarjan), plus self-loops."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(g.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(g):
        if v not in index:
            visit(v)
    return out


def test_no_import_circles():
    found = cycles(graph())
    assert not found, f"import circles: {found}"


@pytest.mark.parametrize(("importer", "imported"), FORBIDDEN, ids=[f"{a}-not-{b}" for a, b in FORBIDDEN])
def test_forbidden_arrows(importer: str, imported: str):
    bad = {m: sorted(t for t in deps if t.split(".")[0] == imported)
           for m, deps in graph().items() if m.split(".")[0] == importer}
    assert not {m: d for m, d in bad.items() if d}, bad


def test_every_package_is_checked():
    """Every top-level folder holding Python code is in PACKAGES, so no arrow escapes the checks."""
    files = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard", "*.py"], cwd=ROOT,
                           capture_output=True, text=True, check=True).stdout.split()
    found = {Path(f).parts[0] for f in files if len(Path(f).parts) > 1} - {"docs", "scripts"}
    assert found <= set(PACKAGES), sorted(found - set(PACKAGES))


def test_the_checks_find_what_they_look_for(tmp_path: Path):
    """The graph sees imports inside functions, relative imports, and reports a circle."""
    for pkg in ("storage", "trainer", "server"):
        (tmp_path / pkg).mkdir()
        (tmp_path / pkg / "__init__.py").write_text("")
    (tmp_path / "storage" / "a.py").write_text("def f():\n    from storage import b\n")
    (tmp_path / "storage" / "b.py").write_text("from . import a\nimport trainer.x\n")
    (tmp_path / "trainer" / "x.py").write_text("")
    g = graph(tmp_path)
    assert g["storage.a"] == {"storage.b"}
    assert g["storage.b"] == {"storage.a", "trainer.x"}
    assert cycles(g) == [["storage.a", "storage.b"]]


def test_the_algorithm_registry_matches_the_run_spec():
    from storage.runspec import ALGO_NAMES
    from trainer.algos import ALGOS

    assert tuple(ALGOS) == ALGO_NAMES
