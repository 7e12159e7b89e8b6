"""imported_ids: the id mapping of imports into a database that had those ids (issue 14).

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-22 01:15:00
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0002"
down_revision: str | None = "0001"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table(
        "imported_ids",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("import_uid", sa.String(length=32), nullable=False),
        sa.Column("kind", sa.String(length=16), nullable=False),
        sa.Column("source_id", sa.Integer(), nullable=False),
        sa.Column("new_id", sa.Integer(), nullable=False),
        sa.Column("source", sa.String(length=1024), nullable=True),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_imported_ids")),
        sqlite_autoincrement=True,
    )
    with op.batch_alter_table("imported_ids", schema=None) as batch_op:
        batch_op.create_index(batch_op.f("ix_imported_ids_import_uid"), ["import_uid"],
                              unique=False)
        batch_op.create_index("ix_imported_ids_kind_source", ["kind", "source_id"],
                              unique=False)


def downgrade() -> None:
    with op.batch_alter_table("imported_ids", schema=None) as batch_op:
        batch_op.drop_index("ix_imported_ids_kind_source")
        batch_op.drop_index(batch_op.f("ix_imported_ids_import_uid"))
    op.drop_table("imported_ids")
