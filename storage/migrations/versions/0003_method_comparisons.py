"""Method comparisons: `method_comparison` (algorithms trained on the same labels over the same
seeds) and `method_comparison_run` (which runs belong to which comparison). A store that has
them already (made from the models before it was versioned) keeps them.

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-23
"""

from __future__ import annotations

import sqlalchemy as sa
import sqlmodel
from alembic import op
from sqlmodel.sql.sqltypes import UTCDateTime

revision = "0003"
down_revision = "0002"
branch_labels = None
depends_on = None

INT = sa.BigInteger().with_variant(sa.Integer(), "sqlite")


def upgrade() -> None:
    if {"method_comparison", "method_comparison_run"} <= set(sa.inspect(op.get_bind()).get_table_names()):
        return
    op.create_table(
        "method_comparison",
        sa.Column("id", INT, nullable=False),
        sa.Column("dataset_id", INT, nullable=False),
        sa.Column("task", sqlmodel.AutoString(), nullable=False),
        sa.Column("spec_json", sqlmodel.AutoString(), nullable=False),
        sa.Column("cancel_requested", sa.Boolean(), nullable=False),
        sa.Column("created_at", UTCDateTime(), nullable=False),
        sa.ForeignKeyConstraint(["dataset_id"], ["dataset.id"]),
        sa.PrimaryKeyConstraint("id"),
    )
    op.create_index("ix_method_comparison_dataset_id", "method_comparison", ["dataset_id"])
    op.create_table(
        "method_comparison_run",
        sa.Column("run_id", INT, nullable=False),
        sa.Column("comparison_id", INT, nullable=False),
        sa.ForeignKeyConstraint(["comparison_id"], ["method_comparison.id"]),
        sa.ForeignKeyConstraint(["run_id"], ["run.id"]),
        sa.PrimaryKeyConstraint("run_id"),
    )
    op.create_index("ix_method_comparison_run_comparison_id", "method_comparison_run", ["comparison_id"])


def downgrade() -> None:
    op.drop_index("ix_method_comparison_run_comparison_id", table_name="method_comparison_run")
    op.drop_table("method_comparison_run")
    op.drop_index("ix_method_comparison_dataset_id", table_name="method_comparison")
    op.drop_table("method_comparison")
