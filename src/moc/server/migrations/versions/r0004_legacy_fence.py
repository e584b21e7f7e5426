"""Version 4 in schema_migrations: mocs from before Alembic refuse the database.

Those mocs read the highest version in schema_migrations and refuse one above 3 ("upgrade
moc before serving this database") rather than serve a schema they do not know. A new
database gets the table too, with this one row.
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0004"
down_revision = "0003"
branch_labels: str | None = None
depends_on: str | None = None

FENCE_VERSION = 4
_TABLE = sa.table(
    "schema_migrations",
    sa.column("version", sa.Integer()),
    sa.column("description", sa.String()),
    sa.column("applied_at", sa.DateTime()),
)


def upgrade() -> None:
    """Create schema_migrations as the hand-written migrations did, if new; add version 4."""
    if not sa.inspect(op.get_bind()).has_table("schema_migrations"):
        op.create_table(
            "schema_migrations",
            sa.Column("version", sa.Integer(), primary_key=True),
            sa.Column("description", sa.String(200), nullable=False),
            sa.Column("applied_at", sa.DateTime(timezone=True), nullable=False),
        )
    op.execute(
        _TABLE.insert().values(
            version=FENCE_VERSION,
            description="the schema is Alembic's from here (table alembic_version)",
            applied_at=sa.func.current_timestamp(),
        )
    )


def downgrade() -> None:
    """Remove version 4 (and the table, if a database of revision 0001 or later made it)."""
    op.execute(_TABLE.delete().where(_TABLE.c.version == FENCE_VERSION))
    left = op.get_bind().execute(sa.select(sa.func.count()).select_from(_TABLE)).scalar()
    if not left:
        op.drop_table("schema_migrations")
