"""No tracked file (code, docs, shipped manifests, results) holds an absolute path of a
development machine: examples use relative paths or placeholders such as `<data folder>`."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
# A path under one of these roots, with at least one name after it. Generic system paths
# (/tmp/x, /usr/lib/..., /data in the image) are not a machine's own and are allowed.
ROOTS = ["work", "root", "home", "Users", "mnt", "scratch"]
MACHINE_PATH = re.compile(r"(?<![\w.~:/-])/(?:" + "|".join(ROOTS) + r")/[\w.-]+")


def machine_paths(text: str) -> list[str]:
    return MACHINE_PATH.findall(text)


def project_files() -> list[Path]:
    """Tracked files and new ones git does not ignore."""
    out = subprocess.run(["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"], cwd=ROOT,
                         capture_output=True, check=True).stdout
    return [ROOT / p for p in out.decode().split("\0") if p and (ROOT / p).is_file()]


def test_the_pattern_finds_machine_paths_and_leaves_the_rest():
    prefix = "/" + "work"
    assert machine_paths(f"PAWS_DATA_DIR={prefix}/paws-repro10k python x.py") == [f"{prefix}/paws-repro10k"]
    assert machine_paths("ckpt=" + "/" + "root/ckpts/a.pt")
    assert machine_paths("`" + "/" + "home/alice/data`")
    for fine in ("/tmp/pgdemo/data", "/usr/lib/postgresql/15/bin/initdb", "PAWS_DATA_DIR=/data",
                 "https://example.org/home/page", "runs/work/x", 'assert "/' + 'work/" not in cmd'):
        assert not machine_paths(fine), fine


def test_no_tracked_file_names_a_development_machines_path():
    found = []
    for path in project_files():
        data = path.read_bytes()
        if b"\0" in data[:8192]:  # binary: checkpoints, pictures, arrays
            continue
        for n, line in enumerate(data.decode("utf-8", errors="replace").splitlines(), 1):
            found += [f"{path.relative_to(ROOT)}:{n}: {hit}" for hit in machine_paths(line)]
    assert not found, "absolute paths of a development machine:\n" + "\n".join(found[:50])
