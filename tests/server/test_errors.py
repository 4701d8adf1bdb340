"""Which exceptions answer 422: `storage.errors.InputError` (bad input), not every ValueError."""

from __future__ import annotations

from fastapi.testclient import TestClient

from server.app import create_app
from server.settings import Settings
from storage.errors import InputError


def test_input_error_is_422_and_any_other_value_error_is_500(tmp_path):
    app = create_app(Settings(admin_token="admin", data_dir=tmp_path))

    @app.get("/api/bad-input")
    def bad_input() -> None:
        raise InputError("n_pairs must be >= 1")

    @app.get("/api/bug")
    def bug() -> None:
        int("not a number")  # a bug's ValueError, raised by the standard library

    client = TestClient(app, raise_server_exceptions=False)
    r = client.get("/api/bad-input")
    assert r.status_code == 422 and r.json()["detail"] == "n_pairs must be >= 1"
    r = client.get("/api/bug")
    assert r.status_code == 500 and "not a number" not in r.text
