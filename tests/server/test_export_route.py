"""GET /api/batches/{id}/export reads `format` (the documented name) and `fmt` (its alias)."""

from __future__ import annotations

import io
import json
import uuid
import zipfile

import numpy as np


def test_export_takes_format_and_its_alias_fmt(client, rendered, admin_h, annotator):
    b = rendered["batch_id"]
    h = annotator("fmt")
    comps = client.get(f"/api/label/next?batch={b}&n=2", headers=h).json()["comparisons"]
    for c, choice in zip(comps, ["left", "right"]):
        assert client.post("/api/label", headers=h, json={"comparison_id": c["id"], "choice": choice,
                                                          "request_id": uuid.uuid4().hex}).status_code == 200
    url = f"/api/batches/{b}/export"
    for query in ("?format=cpl", "?fmt=cpl", "?format=cpl&fmt=cpl"):
        r = client.get(url + query, headers=admin_h)
        assert r.status_code == 200, query
        assert sorted(np.load(io.BytesIO(r.content))["label"].tolist()) == [0.0, 1.0]
    for query in ("", "?format=paws", "?fmt=paws"):
        r = client.get(url + query, headers=admin_h)
        assert r.status_code == 200 and r.content[:2] == b"PK", query
    with zipfile.ZipFile(io.BytesIO(r.content)) as z:  # made by storage.export.export_download
        assert json.loads(z.read("metadata.json"))["command"] == f"GET /api/batches/{b}/export?format=paws"
    assert client.get(url + "?format=xml", headers=admin_h).status_code == 422
    r = client.get(url + "?format=cpl&fmt=paws", headers=admin_h)
    assert r.status_code == 422 and "disagree" in r.json()["detail"]
    params = {p["name"]: p for p in client.get("/openapi.json").json()["paths"][
        "/api/batches/{batch_id}/export"]["get"]["parameters"]}
    assert "format" in params and params["fmt"].get("deprecated") is True
