"""The initial schema: the store as `storage/models.py` made it before migrations existed.

It also adopts such a store (tables, no Alembic version table): a table it lacks is made, a
column it lacks is added with the default its rows get (the hand-made ALTERs the engine used to
run on every open), an index it lacks is made, and every row is kept.

Revision ID: 0001
Revises:
Create Date: 2026-12-16
"""

from __future__ import annotations

from typing import Any

import sqlalchemy as sa
import sqlmodel
from alembic import op
from sqlmodel.sql.sqltypes import UTCDateTime

revision = "0001"
down_revision = None
branch_labels = None
depends_on = None

# Every integer is 64-bit (SQLite's INTEGER is; PostgreSQL's needs BIGINT); every time is UTC.
INT = sa.BigInteger().with_variant(sa.Integer(), "sqlite")
UTC = UTCDateTime()

# What the rows of a store made before a column existed get for it (the models' defaults then).
ADOPT_DEFAULTS: dict[tuple[str, str], Any] = {
    ("dataset", "source"): "generated", ("job", "status"): "queued", ("job", "payload_json"): "{}",
    ("job", "attempts"): 0, ("job", "max_attempts"): 3, ("job", "cancel_requested"): False,
    ("labeller", "kind"): "human", ("batch", "labels_per_pair"): 1, ("batch", "status"): "ready",
    ("batch", "gold_fraction"): 0.0, ("batch", "min_viewing"): True, ("clip", "status"): "pending",
    ("run", "status"): "queued", ("run", "step"): 0, ("run", "cancel_requested"): False,
}


def schema() -> sa.MetaData:
    """This revision's tables and indexes, frozen (the models may have moved on since)."""
    meta = sa.MetaData()
    t = sa.Table(
        'dataset', meta,
        sa.Column('id', INT, nullable=False),
        sa.Column('name', sqlmodel.AutoString(), nullable=False),
        sa.Column('task', sqlmodel.AutoString(), nullable=False),
        sa.Column('path', sqlmodel.AutoString(), nullable=False),
        sa.Column('segment_len', INT, nullable=False),
        sa.Column('horizon', INT, nullable=False),
        sa.Column('n_episodes', INT, nullable=False),
        sa.Column('n_segments', INT, nullable=False),
        sa.Column('seed', INT, nullable=False),
        sa.Column('source', sqlmodel.AutoString(), nullable=False),
        sa.Column('created_at', UTC, nullable=False),
        sa.PrimaryKeyConstraint('id')
    )
    sa.Index('ix_dataset_name', t.c.name, unique=True)
    sa.Index('ix_dataset_task', t.c.task)
    t = sa.Table(
        'job', meta,
        sa.Column('id', INT, nullable=False),
        sa.Column('kind', sqlmodel.AutoString(), nullable=False),
        sa.Column('status', sqlmodel.AutoString(), nullable=False),
        sa.Column('payload_json', sqlmodel.AutoString(), nullable=False),
        sa.Column('worker_id', sqlmodel.AutoString(), nullable=True),
        sa.Column('attempts', INT, nullable=False),
        sa.Column('max_attempts', INT, nullable=False),
        sa.Column('progress', sa.Float(), nullable=True),
        sa.Column('message', sqlmodel.AutoString(), nullable=True),
        sa.Column('result_json', sqlmodel.AutoString(), nullable=True),
        sa.Column('error', sqlmodel.AutoString(), nullable=True),
        sa.Column('cancel_requested', sa.Boolean(), nullable=False),
        sa.Column('created_at', UTC, nullable=False),
        sa.Column('claimed_at', UTC, nullable=True),
        sa.Column('heartbeat_at', UTC, nullable=True),
        sa.Column('finished_at', UTC, nullable=True),
        sa.PrimaryKeyConstraint('id')
    )
    sa.Index('ix_job_kind', t.c.kind)
    sa.Index('ix_job_status', t.c.status)
    t = sa.Table(
        'labeller', meta,
        sa.Column('id', INT, nullable=False),
        sa.Column('name', sqlmodel.AutoString(), nullable=False),
        sa.Column('kind', sqlmodel.AutoString(), nullable=False),
        sa.Column('token_hash', sqlmodel.AutoString(), nullable=True),
        sa.Column('teacher_json', sqlmodel.AutoString(), nullable=True),
        sa.Column('created_at', UTC, nullable=False),
        sa.PrimaryKeyConstraint('id')
    )
    sa.Index('ix_labeller_name', t.c.name, unique=True)
    sa.Index('ix_labeller_token_hash', t.c.token_hash)
    t = sa.Table(
        'batch', meta,
        sa.Column('id', INT, nullable=False),
        sa.Column('dataset_id', INT, nullable=False),
        sa.Column('name', sqlmodel.AutoString(), nullable=False),
        sa.Column('scheme', sqlmodel.AutoString(), nullable=False),
        sa.Column('n_pairs', INT, nullable=False),
        sa.Column('seed', INT, nullable=False),
        sa.Column('labels_per_pair', INT, nullable=False),
        sa.Column('created_at', UTC, nullable=False),
        sa.Column('status', sqlmodel.AutoString(), nullable=False),
        sa.Column('selection_json', sqlmodel.AutoString(), nullable=True),
        sa.Column('select_job_id', INT, nullable=True),
        sa.Column('error', sqlmodel.AutoString(), nullable=True),
        sa.Column('instructions', sqlmodel.AutoString(), nullable=True),
        sa.Column('gold_fraction', sa.Float(), nullable=False),
        sa.Column('min_viewing', sa.Boolean(), nullable=False),
        sa.ForeignKeyConstraint(['dataset_id'], ['dataset.id']),
        sa.PrimaryKeyConstraint('id')
    )
    sa.Index('ix_batch_dataset_id', t.c.dataset_id)
    sa.Index('ix_batch_name', t.c.name)
    t = sa.Table(
        'clip', meta,
        sa.Column('id', INT, nullable=False),
        sa.Column('dataset_id', INT, nullable=False),
        sa.Column('segment', INT, nullable=False),
        sa.Column('camera', sqlmodel.AutoString(), nullable=False),
        sa.Column('size', INT, nullable=False),
        sa.Column('fps', sa.Float(), nullable=False),
        sa.Column('fmt', sqlmodel.AutoString(), nullable=False),
        sa.Column('status', sqlmodel.AutoString(), nullable=False),
        sa.Column('path', sqlmodel.AutoString(), nullable=True),
        sa.Column('frames', INT, nullable=True),
        sa.Column('bytes', INT, nullable=True),
        sa.Column('error', sqlmodel.AutoString(), nullable=True),
        sa.Column('created_at', UTC, nullable=False),
        sa.Column('rendered_at', UTC, nullable=True),
        sa.ForeignKeyConstraint(['dataset_id'], ['dataset.id']),
        sa.PrimaryKeyConstraint('id'),
        sa.UniqueConstraint('dataset_id', 'segment', 'camera', 'size', 'fps', 'fmt')
    )
    sa.Index('ix_clip_dataset_id', t.c.dataset_id)
    sa.Index('ix_clip_look_status', t.c.dataset_id, t.c.camera, t.c.size, t.c.fps, t.c.fmt, t.c.status, t.c.segment)
    sa.Index('ix_clip_status', t.c.status)
    t = sa.Table(
        'run', meta,
        sa.Column('id', INT, nullable=False),
        sa.Column('name', sqlmodel.AutoString(), nullable=False),
        sa.Column('task', sqlmodel.AutoString(), nullable=False),
        sa.Column('algo', sqlmodel.AutoString(), nullable=False),
        sa.Column('seed', INT, nullable=False),
        sa.Column('dataset_id', INT, nullable=False),
        sa.Column('status', sqlmodel.AutoString(), nullable=False),
        sa.Column('config_json', sqlmodel.AutoString(), nullable=False),
        sa.Column('folder', sqlmodel.AutoString(), nullable=False),
        sa.Column('git_revision', sqlmodel.AutoString(), nullable=True),
        sa.Column('step', INT, nullable=False),
        sa.Column('total_steps', INT, nullable=True),
        sa.Column('summary_json', sqlmodel.AutoString(), nullable=True),
        sa.Column('error', sqlmodel.AutoString(), nullable=True),
        sa.Column('cancel_requested', sa.Boolean(), nullable=False),
        sa.Column('job_id', INT, nullable=True),
        sa.Column('created_at', UTC, nullable=False),
        sa.Column('started_at', UTC, nullable=True),
        sa.Column('finished_at', UTC, nullable=True),
        sa.ForeignKeyConstraint(['dataset_id'], ['dataset.id']),
        sa.PrimaryKeyConstraint('id')
    )
    sa.Index('ix_run_algo', t.c.algo)
    sa.Index('ix_run_dataset_id', t.c.dataset_id)
    sa.Index('ix_run_job_id', t.c.job_id)
    sa.Index('ix_run_name', t.c.name, unique=True)
    sa.Index('ix_run_status', t.c.status)
    sa.Index('ix_run_task', t.c.task)
    t = sa.Table(
        'batchview', meta,
        sa.Column('batch_id', INT, nullable=False),
        sa.Column('camera', sqlmodel.AutoString(), nullable=False),
        sa.Column('size', INT, nullable=False),
        sa.Column('fps', sa.Float(), nullable=False),
        sa.Column('fmt', sqlmodel.AutoString(), nullable=False),
        sa.Column('render_job_id', INT, nullable=True),
        sa.ForeignKeyConstraint(['batch_id'], ['batch.id']),
        sa.PrimaryKeyConstraint('batch_id')
    )
    t = sa.Table(
        'comparison', meta,
        sa.Column('id', INT, nullable=False),
        sa.Column('batch_id', INT, nullable=False),
        sa.Column('position', INT, nullable=False),
        sa.Column('seg_1', INT, nullable=False),
        sa.Column('seg_2', INT, nullable=False),
        sa.Column('gold', sqlmodel.AutoString(), nullable=True),
        sa.ForeignKeyConstraint(['batch_id'], ['batch.id']),
        sa.PrimaryKeyConstraint('id'),
        sa.UniqueConstraint('batch_id', 'position')
    )
    sa.Index('ix_comparison_batch_id', t.c.batch_id)
    t = sa.Table(
        'metric', meta,
        sa.Column('id', INT, nullable=False),
        sa.Column('run_id', INT, nullable=False),
        sa.Column('step', INT, nullable=False),
        sa.Column('key', sqlmodel.AutoString(), nullable=False),
        sa.Column('value', sa.Float(), nullable=False),
        sa.Column('created_at', UTC, nullable=False),
        sa.ForeignKeyConstraint(['run_id'], ['run.id']),
        sa.PrimaryKeyConstraint('id')
    )
    sa.Index('ix_metric_key', t.c.key)
    sa.Index('ix_metric_run_id', t.c.run_id)
    sa.Index('ix_metric_step', t.c.step)
    t = sa.Table(
        'label', meta,
        sa.Column('id', INT, nullable=False),
        sa.Column('comparison_id', INT, nullable=False),
        sa.Column('labeller_id', INT, nullable=False),
        sa.Column('choice', sqlmodel.AutoString(), nullable=False),
        sa.Column('shown_at', UTC, nullable=True),
        sa.Column('answered_at', UTC, nullable=False),
        sa.Column('response_ms', sa.Float(), nullable=True),
        sa.Column('request_id', sqlmodel.AutoString(), nullable=True),
        sa.ForeignKeyConstraint(['comparison_id'], ['comparison.id']),
        sa.ForeignKeyConstraint(['labeller_id'], ['labeller.id']),
        sa.PrimaryKeyConstraint('id'),
        sa.UniqueConstraint('comparison_id', 'labeller_id'),
        sa.UniqueConstraint('request_id')
    )
    sa.Index('ix_label_comparison_id', t.c.comparison_id)
    sa.Index('ix_label_labeller_id', t.c.labeller_id)
    t = sa.Table(
        'lease', meta,
        sa.Column('id', INT, nullable=False),
        sa.Column('comparison_id', INT, nullable=False),
        sa.Column('labeller_id', INT, nullable=False),
        sa.Column('batch_id', INT, nullable=False),
        sa.Column('leased_at', sa.Float(), nullable=False),
        sa.Column('expires_at', sa.Float(), nullable=False),
        sa.ForeignKeyConstraint(['batch_id'], ['batch.id']),
        sa.ForeignKeyConstraint(['comparison_id'], ['comparison.id']),
        sa.ForeignKeyConstraint(['labeller_id'], ['labeller.id']),
        sa.PrimaryKeyConstraint('id')
    )
    sa.Index('ix_lease_batch_id', t.c.batch_id)
    sa.Index('ix_lease_comparison_id', t.c.comparison_id)
    sa.Index('ix_lease_comparison_labeller_expires', t.c.comparison_id, t.c.labeller_id, t.c.expires_at)
    sa.Index('ix_lease_expires_at', t.c.expires_at)
    sa.Index('ix_lease_labeller_id', t.c.labeller_id)
    t = sa.Table(
        'retractedrequest', meta,
        sa.Column('request_id', sqlmodel.AutoString(), nullable=False),
        sa.Column('labeller_id', INT, nullable=False),
        sa.Column('comparison_id', INT, nullable=False),
        sa.Column('retracted_at', sa.Float(), nullable=False),
        sa.ForeignKeyConstraint(['comparison_id'], ['comparison.id']),
        sa.ForeignKeyConstraint(['labeller_id'], ['labeller.id']),
        sa.PrimaryKeyConstraint('request_id')
    )
    return meta


def _literal(value: Any, dialect: str) -> str:
    if isinstance(value, bool):
        if dialect == "sqlite":
            return "1" if value else "0"
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    return "'" + str(value).replace("'", "''") + "'"


def upgrade() -> None:
    bind = op.get_bind()
    inspector = sa.inspect(bind)
    have = set(inspector.get_table_names())
    for table in schema().sorted_tables:
        if table.name not in have:
            table.create(bind)  # with its indexes
            continue
        columns = {c["name"] for c in inspector.get_columns(table.name)}
        for column in table.columns:
            if column.name in columns:
                continue
            key = (table.name, column.name)
            if not column.nullable and key not in ADOPT_DEFAULTS:
                raise RuntimeError(f"column {table.name}.{column.name} is NOT NULL without a default: "
                                   "a store made before it cannot be adopted in place")
            default = sa.text(_literal(ADOPT_DEFAULTS[key], bind.dialect.name)) if key in ADOPT_DEFAULTS else None
            op.add_column(table.name, sa.Column(column.name, column.type, nullable=column.nullable, server_default=default))
        indexes = {i["name"] for i in inspector.get_indexes(table.name)}
        for index in table.indexes:
            if index.name not in indexes:
                index.create(bind)


def downgrade() -> None:
    for table in reversed(schema().sorted_tables):
        op.drop_table(table.name)
