"""A data folder with the shared small dataset and a human batch whose clips are really rendered
(both committed: tests/fixtures/small_data.py), and a server app on it."""

from __future__ import annotations

import functools
import logging
import os
import shutil
from pathlib import Path
from typing import Optional

import pytest

from tests.fixtures import small_data

ADMIN = "test-admin-token"
N_PAIRS = small_data.N_PAIRS


@functools.cache
def find_chromium() -> tuple[Optional[str], str]:
    """The Chromium the browser tests drive: `PAWS_CHROMIUM`, else Playwright's own (`playwright
    install chromium`), else Debian's /usr/bin/chromium. Returns (path or None, where it looked)."""
    if os.environ.get("PAWS_CHROMIUM"):
        path = os.environ["PAWS_CHROMIUM"]
        return (path if Path(path).is_file() else None), f"PAWS_CHROMIUM={path}"
    looked = []
    try:
        from playwright.sync_api import sync_playwright

        with sync_playwright() as p:
            own = p.chromium.executable_path
        if Path(own).is_file():
            return own, own
        looked.append(own)
    except Exception as e:  # noqa: BLE001  (no Playwright, or no driver: the next place)
        looked.append(f"Playwright ({e})")
    debian = "/usr/bin/chromium"
    looked.append(debian)
    return (debian if Path(debian).is_file() else None), ", ".join(looked)


def pytest_runtest_setup(item: pytest.Item) -> None:
    """A `browser` test without a Chromium is skipped, and fails where PAWS_REQUIRE_BROWSER=1 (CI)."""
    if item.get_closest_marker("browser") is None:
        return
    path, looked = find_chromium()
    if path is None:
        why = f"no Chromium for the browser tests (looked at {looked}); set PAWS_CHROMIUM"
        if os.environ.get("PAWS_REQUIRE_BROWSER") == "1":
            pytest.fail(why + " (PAWS_REQUIRE_BROWSER=1)", pytrace=False)
        pytest.skip(why)


@pytest.fixture(scope="session")
def chromium() -> str:
    """The path of the Chromium to launch (`find_chromium`); a browser test has one by now."""
    path, looked = find_chromium()
    assert path is not None, f"no Chromium (looked at {looked})"
    return path


@pytest.fixture(scope="session")
def _rendered(tmp_path_factory: pytest.TempPathFactory):
    """The committed small dataset plus its 6-pair batch (no minimum viewing: tests answer at once;
    its own tests turn it on) with the 12 clips rendered at 64 px (tests/fixtures/small_data.py),
    in a data folder of the session."""
    d = tmp_path_factory.mktemp("rendered") / "paws-data"
    made = small_data.load(d, with_batch=True)
    return d, made["dataset_id"], made["batch_id"]


@pytest.fixture
def rendered(_rendered, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, backend: str,
             request: pytest.FixtureRequest) -> dict:
    """A fresh copy of the rendered data folder (and store) for one test: {dir, dataset_id,
    batch_id, database_url (None: the SQLite file in the folder)}."""
    from tests.conftest import use_store

    src, dataset_id, batch_id = _rendered
    dst = tmp_path / "paws-data"
    shutil.copytree(src, dst)
    monkeypatch.setenv("PAWS_DATA_DIR", str(dst))
    url = use_store(request, monkeypatch, backend, rows_of=src / "paws.sqlite")
    return {"dir": dst, "dataset_id": dataset_id, "batch_id": batch_id, "database_url": url}


@pytest.fixture
def client(rendered: dict):
    from fastapi.testclient import TestClient

    from server.app import create_app
    from server.settings import Settings

    app = create_app(Settings(admin_token=ADMIN, data_dir=rendered["dir"], lease_s=60))
    with TestClient(app) as c:
        yield c


class AccessLog(logging.Handler):
    """The formatted lines of uvicorn's access log."""

    def __init__(self) -> None:
        super().__init__()
        self.lines: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.lines.append(self.format(record))


@pytest.fixture
def access_log() -> AccessLog:
    return AccessLog()


@pytest.fixture
def serve_app(rendered: dict, access_log: AccessLog):
    """serve(**settings) -> the base URL of the real app under a real uvicorn, on a free port,
    logging at uvicorn's default level (info); its access log is kept in `access_log.lines`."""
    import socket
    import threading
    import time

    import uvicorn

    from server.app import create_app
    from server.settings import Settings

    servers = []

    def serve(**settings) -> str:
        with socket.socket() as sock:
            sock.bind(("127.0.0.1", 0))
            port = sock.getsockname()[1]
        app = create_app(Settings(**{"admin_token": ADMIN, "data_dir": rendered["dir"], **settings}))
        server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="info"))
        thread = threading.Thread(target=server.run, daemon=True)
        thread.start()
        servers.append((server, thread))
        while not server.started:
            time.sleep(0.05)
        logging.getLogger("uvicorn.access").addHandler(access_log)  # after uvicorn configured it
        return f"http://127.0.0.1:{port}"

    yield serve
    logging.getLogger("uvicorn.access").removeHandler(access_log)
    for server, thread in servers:
        server.should_exit = True
        thread.join(timeout=10)


@pytest.fixture
def admin_h() -> dict:
    return {"Authorization": f"Bearer {ADMIN}"}


@pytest.fixture
def annotator(client, admin_h):
    """make(name) -> the new annotator's auth headers."""
    def make(name: str) -> dict:
        r = client.post("/api/annotators", json={"name": name}, headers=admin_h)
        assert r.status_code == 201, r.text
        return {"Authorization": f"Bearer {r.json()['token']}"}
    return make


class Cut:
    """A switchable cut in a page's connection, routed on the page before it loads (`route`, as
    `label_page["open"](..., before=cut.route)`): while `on`, the requests to `pattern` (only those
    of `method`, where one is given) fail as if the server were unreachable; the rest go through."""

    def __init__(self, pattern: str, method: Optional[str] = None) -> None:
        self.pattern, self.method, self.on = pattern, method, False

    def route(self, page) -> None:
        page.route(self.pattern, self._handle)

    def _handle(self, route) -> None:
        if self.on and self.method in (None, route.request.method):
            route.abort()
        else:
            route.fallback()


@pytest.fixture
def label_page(rendered, serve_app, access_log, chromium):
    """A real uvicorn server on the rendered batch with one annotator `page` and a headless
    Chromium: {base, token, labeller_id, batch_id, dataset_id, open(viewport) -> page, cut, errors}.
    `open(viewport, path, before=f)` calls f(page) before the page loads: a test that cuts requests
    off later routes them there (Chromium may not intercept a live page's next fetch through a route
    added just before it; a route in place from the first request intercepts every one), with
    `cut(pattern, method) -> Cut`: `open(..., before=c.route)`, then `c.on = True` cuts them off."""
    from playwright.sync_api import sync_playwright

    from storage import db
    from storage.labels import create_annotator

    base = serve_app(admin_token="adm")
    with db.session() as s:
        who, token = create_annotator(s, "page")
        labeller_id = who.id
    errors: list[str] = []
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium, headless=True,
                                    args=["--no-sandbox", "--disable-gpu", "--disable-background-networking",
                                          "--disable-component-update", "--disable-sync", "--no-first-run"])

        def open_page(viewport: tuple[int, int] = (1366, 768), path: str = "", before=None):
            page = browser.new_page(viewport={"width": viewport[0], "height": viewport[1]})
            page.on("pageerror", lambda e: errors.append(str(e)))
            if before is not None:
                before(page)
            page.goto(path and f"{base}{path}" or f"{base}/label?batch={rendered['batch_id']}&token={token}")
            return page

        yield {"base": base, "token": token, "labeller_id": labeller_id, "open": open_page, "cut": Cut,
               "errors": errors, "log": access_log, **rendered}
        browser.close()


@pytest.fixture
def assert_accessible():
    """check(page): axe-core, run in the page, finds no serious or critical violation."""
    from axe_playwright_python.sync_playwright import Axe

    def check(page) -> None:
        result = Axe().run(page)
        found = [f"{v['id']}: {v['help']} {[n['target'] for n in v['nodes']]}" for v in result.response["violations"]
                 if v["impact"] in ("serious", "critical")]
        assert found == [], "\n".join(found)
    return check
