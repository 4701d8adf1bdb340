"""Human annotators and oracle teachers never share a name: annotators' names do not begin with
`oracle:` (the teachers' names do), and an oracle never writes as a labeller of another kind."""

from __future__ import annotations

import pytest
from sqlmodel import select

from storage import db
from storage import labels as store
from storage.models import Labeller


@pytest.mark.parametrize("name", ["oracle:expert:sigma=0.3", "ORACLE:x", "  oracle:"])
def test_an_annotator_cannot_take_an_oracle_name(data_dir, name):
    with db.session() as s:
        with pytest.raises(ValueError, match="must not begin with 'oracle:'"):
            store.create_annotator(s, name)
        s.rollback()
        assert list(s.exec(select(Labeller))) == []


def test_an_oracle_refuses_a_name_a_human_holds(data_dir):
    with db.session() as s:  # a store from before the rule may hold one
        s.add(Labeller(name="oracle:return", kind="human", token_hash="x"))
        s.commit()
        with pytest.raises(ValueError, match="'oracle:return' exists and is a human labeller, not an oracle"):
            store.check_oracle_name(s, "oracle:return")
        with pytest.raises(ValueError, match="is a human labeller, not an oracle"):
            store.get_or_create_oracle(s, "oracle:return", {"name": "return"})
        assert store.check_oracle_name(s, "oracle:expert") == "oracle:expert"
        oracle = store.get_or_create_oracle(s, "oracle:expert", {"name": "expert"})
        assert oracle.kind == "oracle" and store.check_oracle_name(s, "oracle:expert") == "oracle:expert"
        assert store.create_annotator(s, "oracle-ish alice")[0].kind == "human"  # the prefix is oracle: only
