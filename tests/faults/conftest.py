"""The fault tests (issue: a crashed database, a full disk, a power cut): `pytest -m faults` runs
them together; the ones that start servers or clusters are `slow` too."""

from __future__ import annotations

import pytest


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", "faults: a fault injected under load (crash, full disk, power cut)")
    config.addinivalue_line("markers", "disk_mib(n): the size of the small file system a full-disk test mounts")
