"""Labs, tokens, objects, versions, files, terms and uploads: the hand-written schema 1.

The DDL is frozen here as schema 1 had it (plain column types, not moc.server.db's): later
changes to the tables are later revisions.
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0001"
down_revision: str | None = None
branch_labels: str | None = None
depends_on: str | None = None

# What moc.server.db's UtcDateTime and JsonText are in the database.
_UTC = sa.DateTime(timezone=True)
_JSON = sa.Text()


def upgrade() -> None:
    """Create the tables and indexes of schema 1."""
    _labs_and_tokens()
    _objects_and_versions()
    _files_terms_and_uploads()


def downgrade() -> None:
    """Drop every table of schema 1 (and so every row)."""
    for table in ("uploads", "terms", "files", "versions", "objects", "tokens", "labs"):
        op.drop_table(table)


def _labs_and_tokens() -> None:
    op.create_table(
        "labs",
        sa.Column("id", sa.Integer(), primary_key=True, autoincrement=True),
        sa.Column("name", sa.String(64), nullable=False, unique=True),
        sa.Column("created_at", _UTC, nullable=False),
    )
    op.create_table(
        "tokens",
        sa.Column("id", sa.Integer(), primary_key=True, autoincrement=True),
        sa.Column("lab_id", sa.Integer(), sa.ForeignKey("labs.id"), nullable=False),
        sa.Column("token_sha256", sa.String(64), nullable=False, unique=True),
        sa.Column("label", sa.String(200), nullable=False),
        sa.Column("created_at", _UTC, nullable=False),
        sa.Column("revoked_at", _UTC, nullable=True),
    )


def _objects_and_versions() -> None:
    op.create_table(
        "objects",
        sa.Column("id", sa.String(64), primary_key=True),
        sa.Column("lab_id", sa.Integer(), sa.ForeignKey("labs.id"), nullable=False),
        sa.Column("created_at", _UTC, nullable=False),
        sa.Column("version_count", sa.Integer(), nullable=False),
        sa.Column("latest_seq", sa.BigInteger(), nullable=True),
    )
    op.create_table(
        "versions",
        sa.Column("seq", sa.Integer(), primary_key=True, autoincrement=True),
        sa.Column("model_id", sa.String(64), nullable=False, unique=True),
        sa.Column("object_id", sa.String(64), sa.ForeignKey("objects.id"), nullable=False),
        sa.Column("version", sa.Integer(), nullable=False),
        sa.Column("lab_id", sa.Integer(), sa.ForeignKey("labs.id"), nullable=False),
        sa.Column("name", sa.String(200), nullable=False),
        sa.Column("robot", sa.String(200), nullable=False),
        sa.Column("site", sa.String(200), nullable=False),
        sa.Column("scan_kind", sa.String(16), nullable=False),
        sa.Column("tags", _JSON, nullable=False),
        sa.Column("description", sa.Text(), nullable=False),
        sa.Column("format_version", sa.String(16), nullable=False),
        sa.Column("created_at", _UTC, nullable=False),
        sa.Column("uploaded_at", _UTC, nullable=False),
        sa.Column("robot_time_s", sa.Float(), nullable=False),
        sa.Column("human_time_s", sa.Float(), nullable=False),
        sa.Column("crop_count", sa.Integer(), nullable=False),
        sa.Column("grasp_attempts", sa.Integer(), nullable=False),
        sa.Column("grasp_successes", sa.Integer(), nullable=False),
        sa.Column("has_depth", sa.Boolean(), nullable=False),
        sa.Column("file_count", sa.Integer(), nullable=False),
        sa.Column("size_bytes", sa.BigInteger(), nullable=False),
        sa.Column("thumbnail_path", sa.String(255), nullable=True),
        sa.Column("summary", _JSON, nullable=False),
        sa.Column("is_latest", sa.Boolean(), nullable=False),
        sa.Column("deleted_at", _UTC, nullable=True),
        sa.UniqueConstraint("object_id", "version", name="uq_versions_object_version"),
    )
    op.create_index("ix_versions_latest_uploaded", "versions", ["is_latest", "uploaded_at", "seq"])
    # Replaced by revision 0002.
    op.create_index("ix_versions_lab_uploaded", "versions", ["lab_id", "uploaded_at", "seq"])
    op.create_index("ix_versions_robot_uploaded", "versions", ["robot", "uploaded_at", "seq"])
    op.create_index("ix_versions_object", "versions", ["object_id", "version"])


def _files_terms_and_uploads() -> None:
    op.create_table(
        "files",
        sa.Column("version_seq", sa.Integer(), sa.ForeignKey("versions.seq"), primary_key=True),
        sa.Column("path", sa.String(255), primary_key=True),
        sa.Column("sha256", sa.String(64), nullable=False),
        sa.Column("size_bytes", sa.BigInteger(), nullable=False),
    )
    op.create_table(
        "terms",
        sa.Column("term", sa.String(64), primary_key=True),
        sa.Column("version_seq", sa.Integer(), sa.ForeignKey("versions.seq"), primary_key=True),
        sa.Column("uploaded_at", _UTC, nullable=False),
    )
    op.create_index("ix_terms_term_uploaded", "terms", ["term", "uploaded_at", "version_seq"])
    op.create_table(
        "uploads",
        sa.Column("id", sa.String(32), primary_key=True),
        sa.Column("lab_id", sa.Integer(), sa.ForeignKey("labs.id"), nullable=False),
        sa.Column("model_id", sa.String(64), nullable=False),
        sa.Column("manifest", _JSON, nullable=False),
        sa.Column("created_at", _UTC, nullable=False),
        sa.Column("committed_seq", sa.Integer(), nullable=True),
        sa.UniqueConstraint("lab_id", "model_id", name="uq_uploads_lab_model"),
    )
