"""Kept answer counts: `comparison.human_answers` (its human labels other than skips) and
`batch.done_pairs` (its pairs with labels_per_pair of them), filled from the labels already stored.

The label page's progress and the lease query read them instead of counting every pair's labels
on each request; `storage.labels` keeps them as labels are written and undone.

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-17
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0002"
down_revision = "0001"
branch_labels = None
depends_on = None

INT = sa.BigInteger().with_variant(sa.Integer(), "sqlite")
COLUMNS = (("comparison", "human_answers"), ("batch", "done_pairs"))


def upgrade() -> None:
    inspector = sa.inspect(op.get_bind())
    for table, column in COLUMNS:
        if column not in {c["name"] for c in inspector.get_columns(table)}:
            op.add_column(table, sa.Column(column, INT, nullable=False, server_default=sa.text("0")))
    op.execute("""
        UPDATE comparison SET human_answers = (
            SELECT count(*) FROM label l JOIN labeller w ON w.id = l.labeller_id
            WHERE l.comparison_id = comparison.id AND w.kind = 'human' AND l.choice != 'skip')""")
    op.execute("""
        UPDATE batch SET done_pairs = (
            SELECT count(*) FROM comparison c
            WHERE c.batch_id = batch.id AND c.human_answers >= batch.labels_per_pair)""")


def downgrade() -> None:
    for table, column in COLUMNS:
        op.drop_column(table, column)
