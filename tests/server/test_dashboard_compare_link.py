"""The dashboard's label table links each batch to comparing methods on its labels: in a real
browser (headless Chromium, Playwright) on a real uvicorn server, the link of a batch that has
labels opens the comparison page with that batch's row marked and its start button focused."""

from __future__ import annotations

import pytest

from storage import db
from storage import labels as store

pytestmark = [pytest.mark.browser]


def test_a_batch_row_links_to_comparing_methods_on_its_labels(label_page, assert_accessible):
    batch = label_page["batch_id"]
    with db.session() as s:
        ids = [c.id for c in store.comparisons(s, batch)][:3]
        store.write_labels(s, labeller_id=label_page["labeller_id"],
                           labels=[store.LabelIn(comparison_id=c, choice="left") for c in ids])
        s.commit()
    page = label_page["open"]((1366, 900), "/dashboard?token=adm")
    link = page.locator(f"#labels a[href='/compare?batch={batch}']")
    link.wait_for(timeout=30_000)
    assert link.count() == 1  # one link a batch, however many labellers it has
    assert_accessible(page)
    link.click()
    page.wait_for_url(f"**/compare?batch={batch}", timeout=30_000)
    row = page.locator("#batches tr.chosen")
    row.wait_for(timeout=30_000)
    assert row.count() == 1 and f"{batch} " in row.locator("td").nth(1).inner_text()
    assert page.evaluate("document.activeElement.dataset.batch") == str(batch)
    assert label_page["errors"] == []
