"""The active evaluation finds its rounds again by their batch names, through the store's own queries."""

from __future__ import annotations

from experiments.active.run import batch_named, holds_rounds, round_names
from storage import db
from storage import labels as store


def test_rounds_are_found_by_name_and_a_store_without_them_is_noticed(dataset):
    sizes = [50, 100]
    names = round_names("uniform", 0, sizes)
    assert names == ["sparse-50-s0", "uniform-r2-50-s0"]
    with db.session() as s:
        other = store.create_batch(s, dataset_id=dataset, pairs=[(4, 5)], scheme="uniform", seed=0, name="other").id
        ids = [store.create_batch(s, dataset_id=dataset, pairs=[(2 * i, 2 * i + 1)], scheme="uniform", seed=0,
                                  name=name).id for i, name in enumerate(names)]
    assert batch_named(dataset, names[1]) == ids[1] and batch_named(dataset, "uniform-r3-100-s0") is None
    assert batch_named(dataset + 1, names[1]) is None

    row = {"scheme": "uniform", "seed": 0, "dataset_id": dataset, "batches": ids}
    assert holds_rounds(row, sizes) and holds_rounds({**row, "batches": ids[:1]}, sizes)
    assert not holds_rounds({**row, "batches": ids[::-1]}, sizes)  # ids given to other names
    assert not holds_rounds({**row, "batches": [ids[0], other]}, sizes)
    assert not holds_rounds({**row, "batches": [ids[0], 999]}, sizes)  # a store that lost the round
    assert not holds_rounds({**row, "dataset_id": dataset + 1}, sizes)
