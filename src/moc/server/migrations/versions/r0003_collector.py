"""uploads.touched_at and a files index by sha256: the hand-written schema 3.

The garbage collector asks which blobs live versions name, and which uploads are stale.
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0003"
down_revision = "0002"
branch_labels: str | None = None
depends_on: str | None = None


def upgrade() -> None:
    """Add uploads.touched_at (when an upload was last opened) and ix_files_sha256."""
    op.add_column("uploads", sa.Column("touched_at", sa.DateTime(timezone=True), nullable=True))
    op.create_index("ix_files_sha256", "files", ["sha256"])


def downgrade() -> None:
    """Drop them again."""
    op.drop_index("ix_files_sha256", table_name="files")
    op.drop_column("uploads", "touched_at")
