"""The API contract: one error body for every error, strict request types, an OpenAPI document
that declares each route's statuses with valid schema objects, and a property-based fuzzer
(schemathesis) against the real app under a real uvicorn that finds no server error and no answer
outside the schema."""

from __future__ import annotations

import sys
import uuid

import pytest

ADMIN = "test-admin-token"  # tests/server/conftest.py


def rid() -> str:
    return uuid.uuid4().hex


def _is_error_body(r) -> bool:
    body = r.json()
    return set(body) == {"detail", "errors"} and isinstance(body["detail"], str) and bool(body["detail"]) \
        and isinstance(body["errors"], list)


def test_every_error_has_one_body_shape(client, rendered, admin_h, annotator):
    h = annotator("shape")
    b, d = rendered["batch_id"], rendered["dataset_id"]
    answers = {
        401: client.get("/api/batches"),
        404: client.get("/api/batches/999", headers=admin_h),
        409: client.post("/api/annotators", json={"name": "shape"}, headers=admin_h),
        # a ValueError of the store, and a request that does not fit the schema
        422: client.get(f"/api/batches/{b}/export?fmt=cpl", headers=admin_h),
        "422 schema": client.post("/api/batches", headers=admin_h, json={"dataset_id": d, "n_pairs": 0}),
        "404 route": client.get("/api/nowhere", headers=admin_h),
        "405": client.delete(f"/api/batches/{b}", headers=admin_h),
        "409 lease": client.post("/api/label", headers=h, json={"comparison_id": 1, "choice": "left",
                                                                "request_id": rid()}),
    }
    for what, r in answers.items():
        assert str(r.status_code) == str(what).split()[0], (what, r.text)
        assert _is_error_body(r), (what, r.text)
    assert "no labels" in answers[422].json()["detail"] and answers[422].json()["errors"] == []
    invalid = answers["422 schema"].json()
    assert invalid["detail"] == "body.n_pairs: Input should be greater than or equal to 1"
    assert invalid["errors"] == [{"loc": ["body", "n_pairs"], "msg": "Input should be greater than or equal to 1",
                                  "type": "greater_than_equal"}]


def test_the_body_limit_answers_the_same_shape(serve_app, rendered):
    import httpx

    base = serve_app(max_body_bytes=100)
    r = httpx.post(f"{base}/api/batches", json={"name": "x" * 200}, headers={"Authorization": f"Bearer {ADMIN}"})
    assert r.status_code == 413 and _is_error_body(r)
    r = httpx.post(f"{base}/api/batches", json={})
    assert r.status_code == 401 and _is_error_body(r)


def test_request_bodies_are_strictly_typed(client, rendered, admin_h, annotator):
    """Booleans are not numbers and strings are not ids: 422 naming the field; nothing stored."""
    h = annotator("strict")
    b, d = rendered["batch_id"], rendered["dataset_id"]
    before = len(client.get("/api/batches", headers=admin_h).json())
    for body, field in [({"dataset_id": d, "n_pairs": 1, "seed": False}, "seed"),
                        ({"dataset_id": True, "n_pairs": 1}, "dataset_id"),
                        ({"dataset_id": d, "n_pairs": "2"}, "n_pairs"),
                        ({"dataset_id": d, "n_pairs": 1, "fps": True}, "fps"),
                        ({"dataset_id": d, "n_pairs": 1, "diversity": "yes"}, "diversity")]:
        r = client.post("/api/batches", headers=admin_h, json=body)
        assert r.status_code == 422 and r.json()["errors"][0]["loc"] == ["body", field], r.text
    assert len(client.get("/api/batches", headers=admin_h).json()) == before
    r = client.post("/api/train", headers=admin_h, json={"dataset_id": d, "seed": False})
    assert r.status_code == 422 and r.json()["errors"][0]["loc"] == ["body", "seed"], r.text
    assert client.get("/api/runs", headers=admin_h).json() == []

    pair = client.get(f"/api/label/next?batch={b}&n=1", headers=h).json()["comparisons"][0]["id"]
    good = {"comparison_id": pair, "choice": "left", "request_id": rid()}
    for bad, field in [({"response_ms": False}, "response_ms"), ({"comparison_id": True}, "comparison_id"),
                       ({"comparison_id": str(pair)}, "comparison_id")]:
        r = client.post("/api/label", headers=h, json={**good, **bad})
        assert r.status_code == 422 and r.json()["errors"][0]["loc"] == ["body", field], r.text
    assert set(client.get(f"/api/batches/{b}/stats", headers=admin_h).json()["counts"].values()) == {0}
    ok = client.post("/api/label", headers=h, json={**good, "response_ms": 1200, "shown_at": "2026-01-02T03:04:05Z"})
    assert ok.status_code == 200, ok.text  # an integer is a number, an ISO time a time


def test_the_openapi_document_declares_statuses_and_valid_schemas(client):
    import jsonschema

    doc = client.get("/openapi.json").json()
    assert doc["openapi"].startswith("3.1")
    for path, ops in doc["paths"].items():
        for method, op in ops.items():
            codes = set(op["responses"])
            if path != "/api/health":
                assert {"400", "401", "413", "422"} <= codes, (method, path)
            if "{" in path:
                assert "404" in codes, (method, path)
            for code, answer in op["responses"].items():
                if code[0] in "45":
                    schema = answer["content"]["application/json"]["schema"]
                    assert schema == {"$ref": "#/components/schemas/ErrorPublic"}, (method, path, code)
    assert "409" in doc["paths"]["/api/label"]["post"]["responses"]
    assert "409" in doc["paths"]["/api/annotators"]["post"]["responses"]
    assert "HTTPValidationError" not in doc["components"]["schemas"]
    for name, schema in doc["components"]["schemas"].items():  # each a valid JSON Schema 2020-12 object
        jsonschema.Draft202012Validator.check_schema(schema)

        def arrays(node, where):
            if isinstance(node, dict):
                if "items" in node:
                    assert isinstance(node["items"], dict), f"{where}: items must be one schema in 3.1"
                for k, v in node.items():
                    arrays(v, f"{where}.{k}")
            elif isinstance(node, list):
                for v in node:
                    arrays(v, where)
        arrays(schema, name)
    metrics = doc["components"]["schemas"]["MetricsPublic"]["properties"]["metrics"]["additionalProperties"]
    assert metrics["items"] == {"type": "array", "items": {"type": "number"}, "minItems": 2, "maxItems": 2,
                                "description": "[step, value]"}


@pytest.mark.slow  # a real server, a few hundred generated requests
def test_fuzzing_the_api_finds_no_server_error_and_no_answer_outside_the_schema(serve_app, rendered):
    """Every operation, with examples drawn from its schema (and some that break it), as the admin
    and as an annotator who holds leases: no 5xx, and every status, content type and body is what
    the OpenAPI document declares."""
    import schemathesis
    from schemathesis import GenerationMode
    from schemathesis.specs.openapi import checks as oas

    from storage import db
    from storage.labels import create_annotator

    if "torch" in sys.modules:  # training earlier in this process flushes denormals (trainer.learn.policy.setup),
        import torch  # and hypothesis refuses to draw floats under that processor state

        torch.set_flush_denormal(False)
    base = serve_app()
    with db.session() as s:
        _, token = create_annotator(s, "fuzz")
    schema = schemathesis.openapi.from_url(f"{base}/openapi.json")
    checks = [schemathesis.checks.not_a_server_error, oas.status_code_conformance, oas.content_type_conformance,
              oas.response_schema_conformance]
    as_admin = {"Authorization": f"Bearer {ADMIN}"}
    as_annotator = {"Authorization": f"Bearer {token}"}
    # The stored batch's ids, so generated requests also reach past the 404s.
    known = {"batch_id": rendered["batch_id"], "clip_id": 1, "job_id": 1}
    failures: list[str] = []
    ran = 0
    for result in schema.get_all_operations():
        operation = result.ok()
        annotator = operation.path.startswith(("/api/label", "/api/clips", "/api/session"))
        headers = as_annotator if annotator else as_admin
        ids = {k: v for k, v in known.items() if "{" + k + "}" in operation.path}
        query = {"batch": rendered["batch_id"]} if operation.path == "/api/label/next" else None
        ran += _fuzz(operation.as_strategy(), headers, checks, failures, operation.label)
        if ids or query:
            ran += _fuzz(operation.as_strategy(path_parameters=ids or None, query=query), headers, checks,
                         failures, operation.label + " (stored ids)")
        # Requests that break the schema must be refused (4xx), never served or crashed on.
        ran += _fuzz(operation.as_strategy(GenerationMode.NEGATIVE), headers,
                     [*checks, oas.negative_data_rejection], failures, operation.label + " (invalid)")
    assert ran > 200
    assert failures == [], "\n".join(failures[:10])


def _fuzz(strategy, headers: dict, checks: list, failures: list[str], label: str) -> int:
    """A few generated requests with `headers`; their failures are collected in `failures`."""
    import hypothesis

    calls = 0

    @hypothesis.settings(max_examples=8, deadline=None, database=None, derandomize=True,
                         suppress_health_check=list(hypothesis.HealthCheck),
                         phases=[hypothesis.Phase.explicit, hypothesis.Phase.generate])
    @hypothesis.given(case=strategy)
    def fuzz(case) -> None:
        nonlocal calls
        # The caller's token comes from `headers`, not from the generator: a request made invalid
        # only in its token (the security scheme's header) is valid once the real one replaces it.
        data = case.meta.phase.data if case.meta is not None else None
        broken = {getattr(data, "parameter", None)} | {m.parameter for m in getattr(data, "mutations", None) or ()}
        hypothesis.assume(not broken & {"Authorization", "authorization"})
        calls += 1
        for name in ("authorization", "x-paws-token", "Authorization", "X-Paws-Token"):
            (case.headers or {}).pop(name, None)
        (case.query or {}).pop("token", None)
        (case.cookies or {}).pop("paws_annotator", None)
        try:
            case.call_and_validate(headers=headers, checks=checks, timeout=30)
        except (Exception, BaseExceptionGroup) as e:  # noqa: BLE001 - every failure is collected, reported at the end
            failures.append(f"{label}: {str(e)[:800]}")

    try:
        fuzz()
    except hypothesis.errors.Unsatisfiable:  # nothing in this operation's schema to break
        pass
    return calls
