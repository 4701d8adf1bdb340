"""An oracle teacher's labeller name holds no path of the machine: a checkpoint outside the
dataset folder is named by its content, so the same checkpoint in another checkout writes as the
same labeller; a dataset's own `levels/...` checkpoint keeps its relative name."""

from __future__ import annotations

import hashlib

from trainer.labelling.teachers import TeacherConfig


def test_a_checkpoint_is_named_by_its_content_not_its_path(tmp_path):
    a, b, c = tmp_path / "one" / "actor.pt", tmp_path / "two" / "actor.pt", tmp_path / "three" / "actor.pt"
    for path, data in ((a, b"weights"), (b, b"weights"), (c, b"other weights")):
        path.parent.mkdir()
        path.write_bytes(data)
    name = TeacherConfig("expert", checkpoint=str(a)).labeller_name()
    assert name == f"oracle:expert:ckpt=sha256:{hashlib.sha256(b'weights').hexdigest()[:16]}"
    assert str(tmp_path) not in name
    assert TeacherConfig("expert", checkpoint=str(b)).labeller_name() == name
    assert TeacherConfig("expert", checkpoint=str(c)).labeller_name() != name
    relative = TeacherConfig("expert", checkpoint="levels/L3_actor.pt", base=str(tmp_path))
    assert relative.labeller_name() == "oracle:expert:ckpt=levels/L3_actor.pt"
