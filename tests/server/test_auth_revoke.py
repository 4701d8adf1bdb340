"""Revoking an annotator's token: two real server processes on one store both refuse a revoked
token within a few seconds, although each had found it before and trusted it; revoked by the
admin route or by `paws annotator revoke`. The annotator's labels stay, its held pairs go back."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest
import typer
from sqlmodel import select
from typer.testing import CliRunner

from cli.annotator import app as annotator_app
from cli.annotator import revoke_cmd
from storage import annotation, db
from storage import labels as store
from storage.annotation import TOKEN_CACHE_S
from storage.clips import set_batch_view
from storage.models import Clip, Label, Labeller, Lease

ROOT = Path(__file__).resolve().parents[2]
ADMIN = "revoke-admin"


def _port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


@pytest.fixture
def two_servers(data_dir: Path, tmp_path: Path):
    """Two `paws serve` processes, each on a port of its own, over one data folder and store."""
    db.engine()  # the store made (and migrated) once, before either process opens it
    env = dict(os.environ, PAWS_ADMIN_TOKEN=ADMIN, PAWS_DATA_DIR=str(data_dir))
    procs, bases, logs = [], [], []
    try:
        for i in range(2):
            port = _port()
            log = tmp_path / f"serve{i}.log"
            procs.append(subprocess.Popen([sys.executable, "-m", "cli", "serve", "--port", str(port)],
                                          env=env, cwd=ROOT, stdout=log.open("w"), stderr=subprocess.STDOUT))
            bases.append(f"http://127.0.0.1:{port}")
            logs.append(log)
        deadline = time.monotonic() + 90
        for proc, log in zip(procs, logs):
            while "Application startup complete" not in log.read_text():
                assert proc.poll() is None and time.monotonic() < deadline, log.read_text()
                time.sleep(0.2)
        yield bases
    finally:
        for proc in procs:
            proc.terminate()
        for proc in procs:
            proc.wait(timeout=30)


def _refused_within(bases: list[str], token: str, limit: float) -> float:
    """Seconds until every server answers 401 to the token (polling all), failing after `limit`."""
    start = time.monotonic()
    left = set(bases)
    while left:
        for base in list(left):
            r = httpx.get(f"{base}/api/label/batches", headers={"Authorization": f"Bearer {token}"}, timeout=30)
            assert r.status_code in (200, 401), r.text
            if r.status_code == 401:
                left.discard(base)
        assert time.monotonic() - start < limit, f"{sorted(left)} still take the revoked token"
        time.sleep(0.1)
    return time.monotonic() - start


@pytest.mark.slow
@pytest.mark.backends
def test_a_revoked_token_is_refused_by_every_server_process(two_servers):
    a, b = two_servers
    admin = {"Authorization": f"Bearer {ADMIN}"}
    made = [httpx.post(f"{a}/api/annotators", json={"name": n}, headers=admin, timeout=30).json()
            for n in ("ann", "cli")]
    for who in made:  # each process finds each token and keeps it
        for base in (a, b):
            for _ in range(3):
                r = httpx.get(f"{base}/api/label/batches",
                              headers={"Authorization": f"Bearer {who['token']}"}, timeout=30)
                assert r.status_code == 200, r.text

    r = httpx.delete(f"{a}/api/annotators/{made[0]['id']}/token", headers=admin, timeout=30)
    assert r.status_code == 200 and r.json()["has_token"] is False, r.text
    # the process that revoked it refuses it at once; the other within its cache's lifetime
    gone = httpx.get(f"{a}/api/label/batches", headers={"Authorization": f"Bearer {made[0]['token']}"}, timeout=30)
    assert gone.status_code == 401
    took = _refused_within([a, b], made[0]["token"], TOKEN_CACHE_S + 5)
    print(f"revoked by the route: both processes refuse it after {took:.2f} s")
    # a body with the revoked token in the session cookie is refused too
    cookie = httpx.post(f"{b}/api/session", cookies={"paws_annotator": made[0]["token"]}, timeout=30)
    assert cookie.status_code == 401

    out = subprocess.run([sys.executable, "-m", "cli", "annotator", "revoke", "cli"], cwd=ROOT,
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "token revoked" in out.stdout
    took = _refused_within([a, b], made[1]["token"], TOKEN_CACHE_S + 5)
    print(f"revoked by the CLI: both processes refuse it after {took:.2f} s")

    listed = {x["name"]: x for x in httpx.get(f"{b}/api/annotators", headers=admin, timeout=30).json()}
    assert listed["ann"]["has_token"] is False and listed["cli"]["has_token"] is False
    # again: nothing changes; unknown ids and malformed ones are refused with a message
    assert httpx.delete(f"{b}/api/annotators/{made[0]['id']}/token", headers=admin, timeout=30).status_code == 200
    missing = httpx.delete(f"{b}/api/annotators/999999/token", headers=admin, timeout=30)
    assert missing.status_code == 404 and "999999" in missing.json()["detail"]
    assert httpx.delete(f"{b}/api/annotators/x/token", headers=admin, timeout=30).status_code == 422
    assert httpx.delete(f"{b}/api/annotators/{made[0]['id']}/token", timeout=30).status_code == 401


def test_revoking_keeps_labels_frees_held_pairs_and_refuses_oracles(dataset):
    with db.session() as s:
        b = store.create_batch(s, dataset_id=dataset, pairs=[(0, 1), (2, 3), (4, 5)], scheme="sparse",
                               seed=1, name="revoke")
        b.min_viewing = False
        set_batch_view(s, batch_id=b.id, camera="default", size=32, fps=20.0, fmt="mp4")
        db.insert_new(s, Clip, [{"dataset_id": dataset, "segment": i, "camera": "default", "size": 32,
                                 "fps": 20.0, "fmt": "mp4", "status": "rendered", "path": "x.mp4"} for i in range(6)])
        who, token = store.create_annotator(s, "dana")
        batch_id, lab = b.id, who.id
        oracle = store.get_or_create_oracle(s, "oracle:expert", {"kind": "expert"})
        s.commit()
    with db.session() as s:
        leased = annotation.next_comparisons(s, batch_id=batch_id, labeller_id=lab, n=3)
        annotation.post_label(s, labeller_id=lab, comparison_id=leased[0].comparison_id, choice="left",
                              request_id="r1", shown_at=None, response_ms=5000.0)
    with db.session() as s:
        open_leases = {x.comparison_id for x in s.exec(select(Lease).where(Lease.labeller_id == lab))}
        assert open_leases >= {x.comparison_id for x in leased[1:]}
        row = annotation.revoke_annotator(s, name="dana")
        assert row.token_hash is None and not annotation.has_token(row)
        assert annotation.annotator_labeller(s, token=token) is None
        held = {x.comparison_id for x in s.exec(select(Lease).where(Lease.labeller_id == lab))}
        assert held <= {leased[0].comparison_id}  # the unanswered pairs are free again
        assert [x.labeller_id for x in s.exec(select(Label)).all()] == [lab]  # the label stays
        with pytest.raises(store.NotFound):
            annotation.revoke_annotator(s, name="nobody")
        with pytest.raises(annotation.NotAnAnnotator):
            annotation.revoke_annotator(s, labeller_id=oracle.id)
        assert s.exec(select(Labeller).where(Labeller.name == "dana")).one().token_hash is None


def test_the_revoke_command_says_what_it_did_and_refuses_unknown_names(data_dir):
    with db.session() as s:
        store.create_annotator(s, "eve")
        store.create_annotator(s, "fay")
    done = CliRunner().invoke(annotator_app, ["revoke", "eve"])
    assert done.exit_code == 0 and "annotator eve" in done.output and "token revoked" in done.output
    with db.session() as s:
        assert s.exec(select(Labeller).where(Labeller.name == "eve")).one().token_hash is None
    listed = CliRunner().invoke(annotator_app, ["list"]).output.splitlines()
    assert [line.split(None, 1)[1] for line in listed] == ["eve  (no token)", "fay"]
    assert isinstance(CliRunner().invoke(annotator_app, ["revoke", "nobody"]).exception, store.NotFound)
    assert CliRunner().invoke(typer_app_of(revoke_cmd), ["fay"]).exit_code == 0


def typer_app_of(command) -> typer.Typer:
    app = typer.Typer()
    app.command()(command)
    return app
