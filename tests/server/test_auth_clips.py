"""An annotator gets a clip only when a batch shown to annotators holds it: a clip of a segment
in no such batch, or in another look than the batch's, is not served (404), even with its file
on disk."""

from __future__ import annotations

from sqlmodel import select

from storage import db
from storage.models import Clip, Comparison


def test_only_clips_of_batches_shown_to_annotators_are_served(client, rendered, annotator):
    h = annotator("clips")
    with db.session() as s:
        used = {x for c in s.exec(select(Comparison).where(Comparison.batch_id == rendered["batch_id"]))
                for x in (c.seg_1, c.seg_2)}
        shown = s.exec(select(Clip).where(Clip.status == "rendered")).first()
        assert shown is not None and shown.segment in used
        spare = min(set(range(60)) - used)
        look = {"camera": shown.camera, "size": shown.size, "fps": shown.fps, "fmt": shown.fmt}
        rows = [Clip(dataset_id=shown.dataset_id, segment=spare, status="rendered", path=shown.path,
                     frames=shown.frames, **look),  # a segment of no batch
                Clip(dataset_id=shown.dataset_id, segment=shown.segment, status="rendered", path=shown.path,
                     frames=shown.frames, **{**look, "size": shown.size + 1})]  # another look
        for r in rows:
            s.add(r)
        s.commit()
        ids = [shown.id, *(r.id for r in rows)]
    assert client.get(f"/api/clips/{ids[0]}", headers=h).status_code == 200
    for clip_id in ids[1:]:
        r = client.get(f"/api/clips/{clip_id}", headers=h)
        assert r.status_code == 404 and r.json()["detail"] == f"clip {clip_id} is in no batch shown to annotators"
    assert client.get(f"/api/clips/{ids[0]}").status_code == 401
